// Small time plots on a 2D canvas: a window of time around the current frame, a cursor at the
// current time, min/max decimation per pixel column when the window holds more samples than
// pixels. Text is drawn with fillText (never as markup); the legend, every series drawn, is
// text in an element below the canvas (textContent), so that it never covers the data and
// names every series however many there are.

export function niceStep(range, target) {
  const raw = range / Math.max(1, target);
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const n = raw / mag;
  return (n < 1.5 ? 1 : n < 3 ? 2 : n < 7 ? 5 : 10) * mag;
}

export function fmt(v, step) {
  if (Math.abs(v) < step * 1e-6) v = 0;
  const digits = Math.max(0, Math.min(6, -Math.floor(Math.log10(step) + 1e-9)));
  return v.toFixed(digits);
}

export class Plot {
  constructor(canvas, title, unit, legend) {
    this.canvas = canvas;
    this.title = title;
    this.unit = unit;
    this.legend = legend;
    this.legendKey = null;
  }

  /** Writes the legend's entries (one per series) when they change. */
  setLegend(series) {
    if (!this.legend) return;
    const key = JSON.stringify(series.map((s) => [s.label, s.color]));
    if (key === this.legendKey) return;
    this.legendKey = key;
    this.legend.textContent = '';
    for (const s of series) {
      const sw = document.createElement('span');
      sw.className = 'pkm-swatch';
      sw.style.background = s.color;
      const k = document.createElement('span');
      k.className = 'pkm-key';
      k.append(sw, document.createTextNode(s.label));
      this.legend.append(k);
    }
  }

  /**
   * @param t Signal of times
   * @param series [{ label, color, frames, value(k) }]
   * @param k current frame; `half` half-width of the window (s), Infinity for the whole run
   */
  draw(t, series, k, half) {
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
    g.font = '11px system-ui, sans-serif';
    const n = t.frames;
    const tn = (i) => t.at(0, i);
    const now = tn(Math.min(k, n - 1));
    let t0 = Number.isFinite(half) ? now - half : tn(0);
    let t1 = Number.isFinite(half) ? now + half : tn(n - 1);
    if (t1 <= t0) t1 = t0 + 1;
    // frames in the window (uniform grid)
    const dt = n > 1 ? (tn(n - 1) - tn(0)) / (n - 1) : 1;
    const i0 = Math.max(0, Math.floor((t0 - tn(0)) / dt));
    const i1 = Math.min(n - 1, Math.ceil((t1 - tn(0)) / dt));
    let lo = Infinity;
    let hi = -Infinity;
    for (const s of series) {
      for (let i = i0; i <= Math.min(i1, s.frames - 1); i++) {
        const v = s.value(i);
        if (Number.isFinite(v)) {
          if (v < lo) lo = v;
          if (v > hi) hi = v;
        }
      }
    }
    if (!Number.isFinite(lo)) {
      lo = -1;
      hi = 1;
    }
    if (hi - lo < 1e-12) {
      const m = Math.max(Math.abs(hi), 1e-6);
      lo -= m * 0.5;
      hi += m * 0.5;
    }
    const pad = (hi - lo) * 0.08;
    lo -= pad;
    hi += pad;
    const L = 52;
    const R = 8;
    const T = 20;
    const B = 18;
    const pw = W - L - R;
    const ph = H - T - B;
    const X = (tt) => L + ((tt - t0) / (t1 - t0)) * pw;
    const Yp = (v) => T + (1 - (v - lo) / (hi - lo)) * ph;
    // axes and grid
    g.strokeStyle = '#3a4252';
    g.fillStyle = '#9aa4b5';
    g.lineWidth = 1;
    const ys = niceStep(hi - lo, 4);
    g.textAlign = 'right';
    g.textBaseline = 'middle';
    for (let v = Math.ceil(lo / ys) * ys; v <= hi; v += ys) {
      const y = Math.round(Yp(v)) + 0.5;
      g.beginPath();
      g.moveTo(L, y);
      g.lineTo(L + pw, y);
      g.stroke();
      g.fillText(fmt(v, ys), L - 4, y);
    }
    const xs = niceStep(t1 - t0, 6);
    g.textAlign = 'center';
    g.textBaseline = 'top';
    for (let v = Math.ceil(t0 / xs) * xs; v <= t1; v += xs) {
      const x = Math.round(X(v)) + 0.5;
      g.beginPath();
      g.moveTo(x, T);
      g.lineTo(x, T + ph);
      g.stroke();
      g.fillText(fmt(v, xs) + ' s', x, T + ph + 3);
    }
    // lines
    g.save();
    g.beginPath();
    g.rect(L, T, pw, ph);
    g.clip();
    for (const s of series) {
      g.strokeStyle = s.color;
      g.lineWidth = 1.3;
      g.beginPath();
      const last = Math.min(i1, s.frames - 1);
      const perPixel = (last - i0 + 1) / pw;
      let pen = false;
      if (perPixel > 2) {
        // min/max per pixel column
        let col = -1;
        let mn = 0;
        let mx = 0;
        const flush = () => {
          if (col < 0) return;
          const x = L + col + 0.5;
          if (!pen) g.moveTo(x, Yp(mx));
          else g.lineTo(x, Yp(mx));
          g.lineTo(x, Yp(mn));
          pen = true;
        };
        for (let i = i0; i <= last; i++) {
          const v = s.value(i);
          if (!Number.isFinite(v)) continue;
          const cx = Math.floor(X(tn(i)) - L);
          if (cx !== col) {
            flush();
            col = cx;
            mn = mx = v;
          } else {
            if (v < mn) mn = v;
            if (v > mx) mx = v;
          }
        }
        flush();
      } else {
        for (let i = i0; i <= last; i++) {
          const v = s.value(i);
          if (!Number.isFinite(v)) {
            pen = false;
            continue;
          }
          const x = X(tn(i));
          const y = Yp(v);
          if (pen) g.lineTo(x, y);
          else g.moveTo(x, y);
          pen = true;
        }
      }
      g.stroke();
    }
    g.restore();
    // cursor
    g.strokeStyle = '#f5f5f5';
    g.setLineDash([3, 3]);
    g.beginPath();
    g.moveTo(Math.round(X(now)) + 0.5, T);
    g.lineTo(Math.round(X(now)) + 0.5, T + ph);
    g.stroke();
    g.setLineDash([]);
    // title and legend
    g.textAlign = 'left';
    g.textBaseline = 'top';
    g.fillStyle = '#dfe4ec';
    g.font = '600 11px system-ui, sans-serif';
    const title = `${this.title} [${this.unit}]`;
    g.fillText(title, L, 2);
    this.setLegend(series);
  }
}
