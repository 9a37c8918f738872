// A small Foxglove WebSocket protocol client (subprotocol foxglove.websocket.v1), the subset
// pkm's live server speaks: serverInfo, advertise, subscribe, binary message data (opcode 1:
// subscription id u32, log time u64, payload), parameters (get, set, subscribe to updates),
// status. The live page uses it like any other client would: it knows nothing the protocol
// does not tell it.

export const SUBPROTOCOL = 'foxglove.websocket.v1';

export class LiveClient {
  /**
   * @param url ws:// address of the server
   * @param handlers { open, close, info, channels, message(topic, msg, logTimeNs), parameters(list, id), status(level, message, id) }
   */
  constructor(url, handlers) {
    this.h = handlers;
    this.channels = new Map(); // channel id -> channel
    this.subs = new Map(); // subscription id -> channel
    this.nextSub = 1;
    this.decoder = new TextDecoder();
    this.messages = 0;
    const ws = (this.ws = new WebSocket(url, [SUBPROTOCOL]));
    ws.binaryType = 'arraybuffer';
    ws.onopen = () => this.h.open && this.h.open();
    ws.onclose = (e) => this.h.close && this.h.close(e.code, e.reason);
    ws.onerror = () => {};
    ws.onmessage = (e) => this.receive(e.data);
  }

  send(obj) {
    if (this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(obj));
  }

  receive(data) {
    if (typeof data === 'string') {
      let m;
      try {
        m = JSON.parse(data);
      } catch (_) {
        return;
      }
      switch (m.op) {
        case 'serverInfo':
          this.h.info && this.h.info(m);
          break;
        case 'advertise':
          for (const ch of m.channels || []) this.channels.set(ch.id, ch);
          this.subscribeAll();
          this.h.channels && this.h.channels([...this.channels.values()]);
          break;
        case 'unadvertise':
          for (const id of m.channelIds || []) this.channels.delete(id);
          break;
        case 'parameterValues':
          this.h.parameters && this.h.parameters(m.parameters || [], m.id);
          break;
        case 'status':
          this.h.status && this.h.status(m.level, m.message, m.id);
          break;
        default:
          break;
      }
      return;
    }
    const view = new DataView(data);
    if (view.byteLength < 13 || view.getUint8(0) !== 1) return;
    const ch = this.subs.get(view.getUint32(1, true));
    if (!ch) return;
    const logTime = view.getBigUint64(5, true);
    let msg;
    try {
      msg = JSON.parse(this.decoder.decode(new Uint8Array(data, 13)));
    } catch (_) {
      return;
    }
    this.messages += 1;
    this.h.message && this.h.message(ch.topic, msg, logTime);
  }

  /** Subscribes to every advertised channel not yet subscribed. */
  subscribeAll() {
    const taken = new Set([...this.subs.values()].map((c) => c.id));
    const subscriptions = [];
    for (const ch of this.channels.values()) {
      if (taken.has(ch.id)) continue;
      const id = this.nextSub++;
      this.subs.set(id, ch);
      subscriptions.push({ id, channelId: ch.id });
    }
    if (subscriptions.length) this.send({ op: 'subscribe', subscriptions });
  }

  getParameters(names, id) {
    this.send({ op: 'getParameters', parameterNames: names, id });
  }

  setParameters(parameters, id) {
    this.send({ op: 'setParameters', parameters, id });
  }

  subscribeParameterUpdates(names) {
    this.send({ op: 'subscribeParameterUpdates', parameterNames: names });
  }

  close() {
    this.ws.close();
  }
}
