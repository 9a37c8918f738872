// Decoding of the data embedded in a replay page (the writer is crates/pkm-sim/src/replay.rs).
//
// The header is JSON; the samples are base64 of a zlib stream of f32 blocks. Each block holds
// `cols × frames` values column by column, and each column is stored as four byte planes
// (all first bytes, then all second bytes, ...), little-endian.

export const FORMAT = 'pkm-replay';
export const VERSION = 1;
export const ENCODING = 'f32le-columns-byteplanes-zlib-base64';

/** A decoded block: column-major f32 values. */
export class Signal {
  constructor(cols, frames, data) {
    this.cols = cols;
    this.frames = frames;
    this.data = data;
  }

  /** Value of column `c` at frame `k`. */
  at(c, k) {
    return this.data[c * this.frames + k];
  }

  /** Copies frame `k` into `out` (an array of at least `cols` numbers). */
  row(k, out) {
    for (let c = 0; c < this.cols; c++) out[c] = this.data[c * this.frames + k];
    return out;
  }
}

function base64Bytes(text) {
  const bin = atob(text.replace(/\s+/g, ''));
  const out = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
  return out;
}

async function inflate(bytes) {
  if (typeof DecompressionStream === 'undefined') {
    throw new Error('this browser has no DecompressionStream (Chrome/Edge 80, Firefox 113, Safari 16.4 or newer are needed)');
  }
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream('deflate'));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

const LITTLE_ENDIAN = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;

function unplane(raw, block) {
  const { cols, frames, offset } = block;
  const out = new Float32Array(cols * frames);
  const bytes = new Uint8Array(out.buffer);
  if (offset + 4 * cols * frames > raw.length) {
    throw new Error(`block ${block.name} (run ${block.run}) lies outside the data`);
  }
  for (let c = 0; c < cols; c++) {
    const base = offset + 4 * c * frames;
    const dst = 4 * c * frames;
    for (let p = 0; p < 4; p++) {
      const src = base + p * frames;
      const lane = LITTLE_ENDIAN ? p : 3 - p;
      for (let k = 0; k < frames; k++) bytes[dst + 4 * k + lane] = raw[src + k];
    }
  }
  return new Signal(cols, frames, out);
}

/** Decodes the page's data: `{ t, xd, runs: [{ ...header run, xm, xt, q, tau }] }`. */
export async function decodeReplay(header, base64) {
  if (header.format !== FORMAT || header.version !== VERSION) {
    throw new Error(`not a pkm replay of version ${VERSION} (format ${header.format}, version ${header.version})`);
  }
  if (header.encoding !== ENCODING) throw new Error(`unknown encoding ${header.encoding}`);
  const raw = await inflate(base64Bytes(base64));
  if (raw.length !== header.raw_bytes) {
    throw new Error(`${raw.length} bytes of data, the header announces ${header.raw_bytes}`);
  }
  const find = (name, run) => {
    const b = header.blocks.find((x) => x.name === name && x.run === run);
    if (!b) throw new Error(`no block ${name} for run ${run}`);
    return unplane(raw, b);
  };
  return {
    t: find('t', null),
    xd: find('x_desired', null),
    runs: header.runs.map((r, i) => ({
      ...r,
      index: i,
      xm: find('x_measured', i),
      xt: find('x_true', i),
      q: find('q', i),
      tau: find('torque', i),
    })),
  };
}
