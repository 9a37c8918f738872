//! The Foxglove WebSocket server (subprotocol `foxglove.websocket.v1`) on its own thread.
//!
//! One thread serves every client with non-blocking sockets: the handshake (the subprotocol,
//! and the token when one is set), `serverInfo` and `advertise` on connection, `subscribe` /
//! `unsubscribe`, binary message data for the subscribed channels, and the parameters
//! capability (the controller's gains: `getParameters`, `setParameters`,
//! `subscribeParameterUpdates`, `unsubscribeParameterUpdates`). `setParameters` is refused
//! unless the run tunes ([`crate::tune`], `--tune`); a client from another machine may tune
//! only through a server that has a token (it then presented it at the handshake). Each
//! request is answered with a `status` (the change accepted, or why not) and the parameters'
//! values.
//!
//! A client that sends garbage (not JSON, an unknown op, binary data), a message larger than
//! [`ServerLimits::max_message_bytes`], more than [`ServerLimits::max_subscriptions`]
//! subscriptions, that does not finish its handshake in time or does not read what it is sent
//! (its send buffer over [`ServerLimits::max_send_buffer_bytes`]) is disconnected and counted
//! under its reason ([`Disconnects`]). Nothing a client does reaches the control loop: the
//! server reads encoded frames from a bounded queue and drops what it cannot send.

use std::collections::{BTreeMap, VecDeque};
use std::io::ErrorKind;
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;
use serde_json::{json, Value};
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{Error as WsError, Message, WebSocket};

mod connect;
mod handshake;
mod http;

use crate::channels::{schema, ChannelDef, Encoded, CHANNELS};
pub use crate::tune::Parameter;
use crate::tune::SharedTuner;
pub use handshake::SUBPROTOCOL;
use handshake::{Check, Refusal};
use http::{Answer, Sniffing};

/// What the server allows a client.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServerLimits {
    /// Clients at once (connected or in their handshake).
    pub max_clients: usize,
    /// Subscriptions per client.
    pub max_subscriptions: usize,
    /// Largest message a client may send (bytes).
    pub max_message_bytes: usize,
    /// Data waiting to be sent to one client before it is disconnected as not reading (bytes).
    pub max_send_buffer_bytes: usize,
    /// Time to finish the WebSocket handshake.
    pub handshake_timeout: Duration,
}

impl Default for ServerLimits {
    fn default() -> Self {
        Self {
            max_clients: 16,
            max_subscriptions: 64,
            max_message_bytes: 64 * 1024,
            max_send_buffer_bytes: 4 * 1024 * 1024,
            handshake_timeout: Duration::from_secs(5),
        }
    }
}

/// Why clients were disconnected, counted.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Disconnects {
    /// Closed by the client.
    pub closed_by_client: u64,
    /// Refused at the handshake: no or a wrong token.
    pub unauthorized: u64,
    /// Refused at the handshake: not the `foxglove.websocket.v1` subprotocol.
    pub wrong_subprotocol: u64,
    /// The handshake failed (not a WebSocket request) or did not finish in time.
    pub bad_handshake: u64,
    /// Refused: too many clients.
    pub too_many_clients: u64,
    /// Not JSON, an unknown op, binary data, or a protocol error.
    pub malformed: u64,
    /// A message over the size limit.
    pub too_large: u64,
    /// More subscriptions than allowed.
    pub too_many_subscriptions: u64,
    /// Did not read: its send buffer overflowed.
    pub not_reading: u64,
    /// The connection failed (reset, broken pipe).
    pub io_error: u64,
    /// Closed by the server at the end of the run.
    pub end_of_run: u64,
}

/// What the server did, at the end.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ServerStats {
    /// Clients that completed the handshake.
    pub clients: u64,
    /// Message data frames sent (all clients).
    pub messages_sent: u64,
    /// Plain HTTP requests answered with the live page.
    pub pages_served: u64,
    /// Plain HTTP requests answered with an error (404 not found, 405 not GET; 401 is
    /// counted as `unauthorized`).
    pub http_refused: u64,
    /// Encoded frames the server did not get because its queue was full.
    pub frames_dropped: u64,
    /// Disconnections by reason.
    pub disconnects: Disconnects,
}

struct Client {
    ws: WebSocket<TcpStream>,
    /// The peer's address, as the audit log names it.
    peer: String,
    /// Whether the peer is this machine.
    loopback: bool,
    /// subscription id → channel id
    subs: BTreeMap<u32, u32>,
    param_subs: bool,
}

struct Pending {
    peer: Option<std::net::SocketAddr>,
    mid: Option<tungstenite::handshake::MidHandshake<tungstenite::ServerHandshake<TcpStream, Check>>>,
    since: Instant,
    refusal: Arc<Mutex<Option<Refusal>>>,
}

/// The server's state, run by [`Server::serve`] on its own thread.
pub struct Server {
    listener: TcpListener,
    token: Option<String>,
    limits: ServerLimits,
    name: String,
    n_joints: usize,
    params: Vec<Parameter>,
    channels: &'static [ChannelDef],
    tuner: Option<SharedTuner>,
    clients: Vec<Client>,
    pending: Vec<Pending>,
    sniffing: Vec<Sniffing>,
    answers: Vec<Answer>,
    page: Option<Arc<[u8]>>,
    stats: ServerStats,
    ws_config: WebSocketConfig,
}

enum Drop {
    Closed,
    Malformed,
    TooLarge,
    TooManySubs,
    NotReading,
    Io,
}

fn ws_error(e: &WsError) -> Option<Drop> {
    match e {
        WsError::Io(e) if e.kind() == ErrorKind::WouldBlock => None,
        WsError::ConnectionClosed | WsError::AlreadyClosed => Some(Drop::Closed),
        WsError::Capacity(_) => Some(Drop::TooLarge),
        WsError::WriteBufferFull(_) => Some(Drop::NotReading),
        WsError::Io(_) | WsError::Protocol(tungstenite::error::ProtocolError::ResetWithoutClosingHandshake) => {
            Some(Drop::Io)
        }
        _ => Some(Drop::Malformed),
    }
}

impl Server {
    /// A server on `listener` (made non-blocking here).
    pub fn new(
        listener: TcpListener,
        token: Option<String>,
        limits: ServerLimits,
        name: String,
        n_joints: usize,
        params: Vec<Parameter>,
    ) -> std::io::Result<Self> {
        listener.set_nonblocking(true)?;
        let mut ws_config = WebSocketConfig::default();
        ws_config.max_message_size = Some(limits.max_message_bytes);
        ws_config.max_frame_size = Some(limits.max_message_bytes);
        ws_config.write_buffer_size = (limits.max_send_buffer_bytes / 4).min(128 * 1024);
        ws_config.max_write_buffer_size = limits.max_send_buffer_bytes;
        Ok(Self {
            listener,
            token,
            limits,
            name,
            n_joints,
            params,
            channels: &CHANNELS,
            tuner: None,
            clients: Vec::new(),
            pending: Vec::new(),
            sniffing: Vec::new(),
            answers: Vec::new(),
            page: None,
            stats: ServerStats::default(),
            ws_config,
        })
    }

    /// Serves `channels` instead of the loop's ([`CHANNELS`]).
    pub fn with_channels(mut self, channels: &'static [ChannelDef]) -> Self {
        self.channels = channels;
        self
    }

    /// Takes the parameters from `tuner` (and their changes to it) instead of the fixed list.
    pub fn with_tuner(mut self, tuner: SharedTuner) -> Self {
        self.tuner = Some(tuner);
        self
    }

    /// Serves `page` (an HTML document) to plain HTTP requests for `/` (the live page).
    pub fn with_page(mut self, page: Arc<[u8]>) -> Self {
        self.page = Some(page);
        self
    }

    /// Serves until the queue `rx` is closed (its sender dropped: the pump is done) and
    /// empty, then closes every client; `subscribed` is set once a client subscribed to a
    /// channel.
    pub fn serve(mut self, rx: Receiver<Arc<Encoded>>, subscribed: &AtomicBool) -> ServerStats {
        let mut queue: VecDeque<Arc<Encoded>> = VecDeque::new();
        loop {
            let mut busy = false;
            let mut closed = false;
            loop {
                match rx.try_recv() {
                    Ok(e) => {
                        queue.push_back(e);
                        busy = true;
                    }
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => {
                        closed = true;
                        break;
                    }
                }
            }
            busy |= self.accept();
            busy |= self.sniff_all();
            busy |= self.handshakes();
            busy |= self.read_all();
            if let Some(t) = &self.tuner {
                busy |= t.lock().unwrap_or_else(|e| e.into_inner()).poll() > 0;
            }
            while let Some(e) = queue.pop_front() {
                self.send_data(&e);
            }
            self.flush_all();
            if self.clients.iter().any(|c| !c.subs.is_empty()) {
                subscribed.store(true, Ordering::Release);
            }
            if closed && queue.is_empty() {
                break;
            }
            if !busy {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        self.close_all();
        self.stats
    }

    fn connected(&mut self, ws: WebSocket<TcpStream>, peer: Option<std::net::SocketAddr>) {
        self.stats.clients += 1;
        let mut c = Client {
            ws,
            peer: peer.map_or_else(|| "unknown".to_string(), |p| p.to_string()),
            loopback: peer.is_some_and(|p| p.ip().is_loopback()),
            subs: BTreeMap::new(),
            param_subs: false,
        };
        // the tuning's state and bounds, for clients that draw gain controls (the live page)
        let (tune, bounds) = match &self.tuner {
            Some(t) => {
                let t = t.lock().unwrap_or_else(|e| e.into_inner());
                (t.enabled(), t.summary().bounds.to_string())
            }
            None => (false, "{}".to_string()),
        };
        let info = json!({
            "op": "serverInfo",
            "name": self.name,
            "capabilities": ["parameters", "parametersSubscribe"],
            "supportedEncodings": [],
            "metadata": {
                "joints": self.n_joints.to_string(),
                "tune": if tune { "on" } else { "off" },
                "tuning_bounds": bounds,
            },
            "sessionId": std::process::id().to_string(),
        });
        let channels: Vec<Value> = self
            .channels
            .iter()
            .map(|ch| {
                json!({
                    "id": ch.id,
                    "topic": ch.topic,
                    "encoding": "json",
                    "schemaName": ch.schema_name,
                    "schema": schema(ch.id, self.n_joints).map(|s| s.to_string()).unwrap_or_default(),
                    "schemaEncoding": "jsonschema",
                })
            })
            .collect();
        let adv = json!({ "op": "advertise", "channels": channels });
        let r =
            c.ws.write(Message::text(info.to_string()))
                .and_then(|_| c.ws.write(Message::text(adv.to_string())));
        if let Err(e) = r {
            if let Some(d) = ws_error(&e) {
                self.count(d);
                return;
            }
        }
        self.clients.push(c);
    }

    fn count(&mut self, d: Drop) {
        let c = &mut self.stats.disconnects;
        match d {
            Drop::Closed => c.closed_by_client += 1,
            Drop::Malformed => c.malformed += 1,
            Drop::TooLarge => c.too_large += 1,
            Drop::TooManySubs => c.too_many_subscriptions += 1,
            Drop::NotReading => c.not_reading += 1,
            Drop::Io => c.io_error += 1,
        }
    }

    fn read_all(&mut self) -> bool {
        let mut any = false;
        let mut i = 0;
        while i < self.clients.len() {
            let mut drop = None;
            // a bounded number of messages per client and pass, so that one client cannot
            // keep the server to itself
            for _ in 0..64 {
                match self.clients[i].ws.read() {
                    Ok(msg) => {
                        any = true;
                        if let Err(d) = self.handle(i, msg) {
                            drop = Some(d);
                            break;
                        }
                    }
                    Err(e) => {
                        drop = ws_error(&e);
                        break;
                    }
                }
            }
            match drop {
                Some(d) => {
                    let mut c = self.clients.swap_remove(i);
                    if !matches!(d, Drop::Closed | Drop::Io) {
                        let _ = c.ws.close(None);
                        let _ = c.ws.flush();
                    }
                    self.count(d);
                }
                None => i += 1,
            }
        }
        any
    }

    fn reply(&mut self, i: usize, v: Value) -> Result<(), Drop> {
        match self.clients[i].ws.write(Message::text(v.to_string())) {
            Ok(()) => Ok(()),
            Err(e) => ws_error(&e).map_or(Ok(()), Err),
        }
    }

    fn status(&mut self, i: usize, level: u8, message: &str, id: Option<&Value>) -> Result<(), Drop> {
        let mut v = json!({ "op": "status", "level": level, "message": message });
        if let Some(id) = id {
            v["id"] = id.clone();
        }
        self.reply(i, v)
    }

    fn param_values(&self, names: Option<&Vec<Value>>, id: Option<&Value>) -> Value {
        let wanted: Option<Vec<&str>> = names.map(|n| n.iter().filter_map(Value::as_str).collect());
        let all = match &self.tuner {
            Some(t) => t.lock().unwrap_or_else(|e| e.into_inner()).parameters(),
            None => self.params.clone(),
        };
        let params: Vec<Value> = all
            .iter()
            .filter(|p| {
                wanted
                    .as_ref()
                    .is_none_or(|w| w.is_empty() || w.contains(&p.name.as_str()))
            })
            .map(|p| {
                let ty = if p.value.is_array() {
                    "float64_array"
                } else if p.value.is_boolean() {
                    "boolean"
                } else {
                    "float64"
                };
                json!({ "name": p.name, "value": p.value, "type": ty })
            })
            .collect();
        let mut v = json!({ "op": "parameterValues", "parameters": params });
        if let Some(id) = id {
            v["id"] = id.clone();
        }
        v
    }

    fn handle(&mut self, i: usize, msg: Message) -> Result<(), Drop> {
        let text = match &msg {
            Message::Text(t) => t.to_string(),
            Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => return Ok(()),
            Message::Close(_) => return Err(Drop::Closed),
            Message::Binary(_) => return Err(Drop::Malformed),
        };
        let v: Value = serde_json::from_str(&text).map_err(|_| Drop::Malformed)?;
        let op = v.get("op").and_then(Value::as_str).ok_or(Drop::Malformed)?;
        let id = v.get("id");
        match op {
            "subscribe" => {
                let subs = v
                    .get("subscriptions")
                    .and_then(Value::as_array)
                    .ok_or(Drop::Malformed)?;
                if subs.len() + self.clients[i].subs.len() > self.limits.max_subscriptions {
                    return Err(Drop::TooManySubs);
                }
                for s in subs {
                    let sid = s.get("id").and_then(Value::as_u64).ok_or(Drop::Malformed)?;
                    let ch = s.get("channelId").and_then(Value::as_u64).ok_or(Drop::Malformed)?;
                    let (Ok(sid), Ok(ch)) = (u32::try_from(sid), u32::try_from(ch)) else {
                        return Err(Drop::Malformed);
                    };
                    if !self.channels.iter().any(|c| c.id == ch) {
                        self.status(i, 2, &format!("no channel {ch}"), None)?;
                        continue;
                    }
                    let c = &mut self.clients[i];
                    if c.subs.contains_key(&sid) || c.subs.values().any(|&x| x == ch) {
                        self.status(
                            i,
                            1,
                            &format!("subscription {sid} or channel {ch} already subscribed"),
                            None,
                        )?;
                        continue;
                    }
                    c.subs.insert(sid, ch);
                }
                Ok(())
            }
            "unsubscribe" => {
                let ids = v
                    .get("subscriptionIds")
                    .and_then(Value::as_array)
                    .ok_or(Drop::Malformed)?;
                for sid in ids {
                    let sid = sid.as_u64().ok_or(Drop::Malformed)?;
                    if let Ok(sid) = u32::try_from(sid) {
                        self.clients[i].subs.remove(&sid);
                    }
                }
                Ok(())
            }
            "getParameters" => {
                let names = v.get("parameterNames").and_then(Value::as_array);
                let r = self.param_values(names, id);
                self.reply(i, r)
            }
            "setParameters" => {
                let params = v.get("parameters").and_then(Value::as_array).ok_or(Drop::Malformed)?;
                if params.len() > 64 {
                    return Err(Drop::Malformed);
                }
                let mut names = Vec::new();
                for p in params {
                    let name = p.get("name").and_then(Value::as_str).ok_or(Drop::Malformed)?;
                    let value = p.get("value").cloned().unwrap_or(Value::Null);
                    names.push(Value::from(name));
                    let (level, message) = self.set_parameter(i, name, &value);
                    self.status(i, level, &message, id)?;
                }
                let r = self.param_values(Some(&names), id);
                self.reply(i, r)?;
                self.parameter_update(i, &names)
            }
            "subscribeParameterUpdates" => {
                self.clients[i].param_subs = true;
                Ok(())
            }
            "unsubscribeParameterUpdates" => {
                self.clients[i].param_subs = false;
                Ok(())
            }
            other => {
                let m = format!("unknown op {:?}: ignored", other.chars().take(64).collect::<String>());
                self.status(i, 2, &m, None)
            }
        }
    }

    /// One parameter of a `setParameters` from client `i`: the status level (0 info, 2
    /// error) and the message it is answered with.
    fn set_parameter(&mut self, i: usize, name: &str, value: &Value) -> (u8, String) {
        let name: String = name.chars().take(128).collect();
        let Some(t) = &self.tuner else {
            return (
                2,
                format!("{name}: the gains are read-only in this run (start it with --tune)"),
            );
        };
        let mut t = t.lock().unwrap_or_else(|e| e.into_inner());
        let c = &self.clients[i];
        if t.enabled() && !c.loopback && self.token.is_none() {
            return (
                2,
                format!("{name}: tuning from another machine needs a server started with --token"),
            );
        }
        match t.set(&name, value, &c.peer) {
            Ok(m) => (0, m),
            Err(m) => (2, m),
        }
    }

    /// After a change: the new values to every other client that subscribed to parameter
    /// updates.
    fn parameter_update(&mut self, from: usize, names: &[Value]) -> Result<(), Drop> {
        let update = self.param_values(Some(&names.to_vec()), None);
        let text = update.to_string();
        let mut result = Ok(());
        for j in 0..self.clients.len() {
            if self.clients[j].param_subs {
                let r = match self.clients[j].ws.write(Message::text(text.clone())) {
                    Ok(()) => Ok(()),
                    Err(e) => ws_error(&e).map_or(Ok(()), Err),
                };
                if j == from {
                    result = r;
                }
            }
        }
        result
    }

    fn send_data(&mut self, e: &Encoded) {
        let mut i = 0;
        while i < self.clients.len() {
            let mut failed = None;
            let c = &mut self.clients[i];
            for (&sid, &ch) in &c.subs {
                let Some(payload) = self
                    .channels
                    .iter()
                    .position(|d| d.id == ch)
                    .and_then(|p| e.payloads.get(p))
                else {
                    continue;
                };
                let mut buf = Vec::with_capacity(13 + payload.len());
                buf.push(0x01);
                buf.extend_from_slice(&sid.to_le_bytes());
                buf.extend_from_slice(&e.log_time_ns.to_le_bytes());
                buf.extend_from_slice(payload);
                match c.ws.write(Message::binary(buf)) {
                    Ok(()) => self.stats.messages_sent += 1,
                    Err(err) => {
                        if let Some(d) = ws_error(&err) {
                            failed = Some(d);
                            break;
                        }
                        self.stats.messages_sent += 1;
                    }
                }
            }
            match failed {
                Some(d) => {
                    let c = self.clients.swap_remove(i);
                    drop(c);
                    self.count(d);
                }
                None => i += 1,
            }
        }
    }

    fn flush_all(&mut self) {
        let mut i = 0;
        while i < self.clients.len() {
            match self.clients[i].ws.flush() {
                Ok(()) => i += 1,
                Err(e) => match ws_error(&e) {
                    None => i += 1,
                    Some(d) => {
                        self.clients.swap_remove(i);
                        self.count(d);
                    }
                },
            }
        }
    }

    fn close_all(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(2);
        for c in &mut self.clients {
            let _ = c.ws.close(None);
        }
        // the last data and the close frames, within a bounded time
        while !self.clients.is_empty() && Instant::now() < deadline {
            let mut i = 0;
            while i < self.clients.len() {
                let c = &mut self.clients[i];
                let done = match c.ws.flush() {
                    Ok(()) => match c.ws.read() {
                        Err(WsError::Io(e)) if e.kind() == ErrorKind::WouldBlock => false,
                        Ok(_) => false,
                        Err(_) => true,
                    },
                    Err(WsError::Io(e)) if e.kind() == ErrorKind::WouldBlock => false,
                    Err(_) => true,
                };
                if done {
                    self.clients.swap_remove(i);
                    self.stats.disconnects.end_of_run += 1;
                } else {
                    i += 1;
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        self.stats.disconnects.end_of_run += self.clients.len() as u64;
        self.clients.clear();
    }
}
