// A strip chart on a 2D canvas: the last `span` seconds of a few series, newest at the right,
// min/max per pixel column when there are more samples than columns. The samples live in a
// fixed ring (no growth however long the run); text is drawn with fillText and the legend is
// text below the canvas, so that it never covers the data.

import { fmt, niceStep } from '../plots.js';

export class StripChart {
  /**
   * @param canvas the canvas
   * @param legend element below the canvas for the series' names
   * @param title title drawn in the chart
   * @param unit unit of the values
   * @param series [{ label, color }]
   * @param capacity samples kept
   */
  constructor(canvas, legend, title, unit, series, capacity = 30000) {
    this.canvas = canvas;
    this.title = title;
    this.unit = unit;
    this.series = series;
    this.cap = capacity;
    this.t = new Float64Array(capacity);
    this.v = series.map(() => new Float64Array(capacity));
    this.n = 0; // samples stored
    this.head = 0; // next write index
    legend.textContent = '';
    for (const s of series) {
      const sw = document.createElement('span');
      sw.className = 'pkm-swatch';
      sw.style.background = s.color;
      const k = document.createElement('span');
      k.className = 'pkm-key';
      k.append(sw, document.createTextNode(s.label));
      legend.append(k);
    }
  }

  /** One sample: time `t` (s) and one value per series (null or NaN: a gap). */
  push(t, values) {
    const i = this.head;
    this.t[i] = t;
    for (let s = 0; s < this.v.length; s++) {
      const x = values[s];
      this.v[s][i] = x === null || x === undefined ? NaN : x;
    }
    this.head = (i + 1) % this.cap;
    if (this.n < this.cap) this.n += 1;
  }

  clear() {
    this.n = 0;
    this.head = 0;
  }

  /** Index of the k-th stored sample, oldest first. */
  at(k) {
    return (this.head - this.n + k + this.cap) % this.cap;
  }

  draw(span) {
    const c = this.canvas;
    const dpr = window.devicePixelRatio || 1;
    const W = Math.max(50, c.clientWidth);
    const H = Math.max(50, c.clientHeight);
    if (c.width !== Math.round(W * dpr) || c.height !== Math.round(H * dpr)) {
      c.width = Math.round(W * dpr);
      c.height = Math.round(H * dpr);
    }
    const g = c.getContext('2d');
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, W, H);
    g.font = '11px sans-serif';
    const L = 52;
    const R = 8;
    const T = 16;
    const B = 18;
    const pw = W - L - R;
    const ph = H - T - B;
    g.fillStyle = '#c9d1dc';
    g.fillText(`${this.title} [${this.unit}]`, L, 11);
    if (this.n === 0) {
      g.fillStyle = '#7d8796';
      g.fillText('waiting for data', L + 8, T + ph / 2);
      return;
    }
    const tEnd = this.t[this.at(this.n - 1)];
    const t0 = tEnd - span;
    // first sample in the window
    let k0 = 0;
    while (k0 < this.n - 1 && this.t[this.at(k0)] < t0) k0++;
    let lo = Infinity;
    let hi = -Infinity;
    for (const v of this.v) {
      for (let k = k0; k < this.n; k++) {
        const x = v[this.at(k)];
        if (x < lo) lo = x;
        if (x > hi) hi = x;
      }
    }
    if (!(lo <= hi)) {
      lo = -1;
      hi = 1;
    } else if (hi - lo < 1e-12 * Math.max(1, Math.abs(hi))) {
      const m = Math.max(1e-9, Math.abs(hi) * 0.1);
      lo -= m;
      hi += m;
    }
    const pad = (hi - lo) * 0.06;
    lo -= pad;
    hi += pad;
    const X = (t) => L + ((t - t0) / span) * pw;
    const Yv = (v) => T + (1 - (v - lo) / (hi - lo)) * ph;
    // grid and ticks
    g.strokeStyle = '#2c3340';
    g.fillStyle = '#8d97a6';
    g.lineWidth = 1;
    const ys = niceStep(hi - lo, 4);
    for (let y = Math.ceil(lo / ys) * ys; y <= hi; y += ys) {
      const py = Math.round(Yv(y)) + 0.5;
      g.beginPath();
      g.moveTo(L, py);
      g.lineTo(L + pw, py);
      g.stroke();
      const s = fmt(y, ys);
      g.fillText(s, L - 6 - g.measureText(s).width, py + 4);
    }
    const xs = niceStep(span, 5);
    for (let x = Math.ceil(t0 / xs) * xs; x <= tEnd + 1e-9; x += xs) {
      const px = Math.round(X(x)) + 0.5;
      g.beginPath();
      g.moveTo(px, T);
      g.lineTo(px, T + ph);
      g.stroke();
      const s = fmt(x, xs);
      const w = g.measureText(s).width;
      g.fillText(s, Math.min(L + pw - w, Math.max(L, px - w / 2)), H - 4);
    }
    g.strokeStyle = '#4a5366';
    g.strokeRect(L + 0.5, T + 0.5, pw, ph);
    // series: min/max per pixel column
    g.save();
    g.beginPath();
    g.rect(L, T, pw, ph);
    g.clip();
    for (let s = 0; s < this.v.length; s++) {
      const v = this.v[s];
      g.strokeStyle = this.series[s].color;
      g.lineWidth = 1.3;
      g.beginPath();
      let col = -1;
      let cmin = 0;
      let cmax = 0;
      let open = false;
      const flush = () => {
        if (col < 0) return;
        const a = Yv(cmin);
        const b = Yv(cmax);
        if (!open) {
          g.moveTo(L + col, a);
          open = true;
        } else g.lineTo(L + col, a);
        if (b !== a) g.lineTo(L + col, b);
      };
      for (let k = k0; k < this.n; k++) {
        const i = this.at(k);
        const x = v[i];
        if (Number.isNaN(x)) {
          flush();
          col = -1;
          open = false;
          continue;
        }
        const pc = Math.floor(X(this.t[i]) - L);
        if (pc !== col) {
          flush();
          col = pc;
          cmin = cmax = x;
        } else {
          if (x < cmin) cmin = x;
          if (x > cmax) cmax = x;
        }
      }
      flush();
      g.stroke();
    }
    g.restore();
  }
}
