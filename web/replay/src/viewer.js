// The replay viewer: the 3D scene of every run, the playback, the error markers and trails,
// the legend and the plots. Every user string (labels, scenario name and description) is
// inserted as text (textContent, fillText), never as markup.

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { Line2 } from 'three/addons/lines/Line2.js';
import { LineGeometry } from 'three/addons/lines/LineGeometry.js';
import { LineMaterial } from 'three/addons/lines/LineMaterial.js';
import { elbow, inverse, platePoint } from './kinematics.js';
import { Plot } from './plots.js';
import { RobotView } from './robot.js';

// The runs' colours come with the header (one per run, as in the run's figures); this is the
// same palette for pages written without them.
const PALETTE = ['#1f77b4', '#d62728', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b', '#e377c2', '#7f7f7f', '#bcbd22', '#17becf'];
const AXIS_COLORS = ['#ff6b5e', '#6fd36a', '#5aa0ff', '#e0c05a'];
const SPEEDS = [2, 1, 0.5, 0.25, 0.1, 0.05, 0.01];
const WINDOWS = [
  ['±0.5 s', 0.5],
  ['±1 s', 1],
  ['±2.5 s', 2.5],
  ['±10 s', 10],
  ['whole run', Infinity],
];
// error colour scale: blue, cyan, green, yellow, red
const STOPS = [
  [0.23, 0.44, 0.85],
  [0.25, 0.76, 0.79],
  [0.48, 0.82, 0.32],
  [0.99, 0.85, 0.15],
  [0.91, 0.27, 0.24],
];

function colormap(v, out) {
  const x = Math.min(1, Math.max(0, v)) * (STOPS.length - 1);
  const i = Math.min(STOPS.length - 2, Math.floor(x));
  const f = x - i;
  for (let c = 0; c < 3; c++) out[c] = STOPS[i][c] * (1 - f) + STOPS[i + 1][c] * f;
  return out;
}

/** Creates an element; string children become text nodes. */
function el(tag, props = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (k === 'class') e.className = v;
    else if (k === 'text') e.textContent = v;
    else if (k === 'style') e.style.cssText = v;
    else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v);
  }
  for (const c of children) if (c !== null && c !== undefined) e.append(c);
  return e;
}

/** `#frame=250&mag=100&mode=side&focus=1&speed=0.5&window=2.5&trail=1&play=1` */
export function parseHash(hash) {
  const p = new URLSearchParams((hash || '').replace(/^#/, ''));
  const num = (k) => (p.has(k) && Number.isFinite(Number(p.get(k))) ? Number(p.get(k)) : undefined);
  return {
    frame: num('frame'),
    t: num('t'),
    mag: num('mag'),
    focus: num('focus'),
    speed: num('speed'),
    window: num('window'),
    trail: num('trail'),
    zoom: num('zoom'),
    target: p.get('target') || undefined,
    mode: p.get('mode') || undefined,
    view: p.get('view') || undefined,
    play: p.get('play') === '1',
  };
}

function percentile(values, p) {
  const v = values.filter(Number.isFinite).sort((a, b) => a - b);
  if (v.length === 0) return 0;
  return v[Math.min(v.length - 1, Math.floor(p * (v.length - 1)))];
}

function niceCeil(v) {
  if (!(v > 0)) return 1;
  const mag = Math.pow(10, Math.floor(Math.log10(v)));
  for (const m of [1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10]) if (m * mag >= v) return m * mag;
  return 10 * mag;
}

function textSprite(text, color) {
  const c = document.createElement('canvas');
  const g = c.getContext('2d');
  const font = '600 44px system-ui, sans-serif';
  g.font = font;
  const w = Math.ceil(g.measureText(text).width) + 28;
  c.width = w;
  c.height = 64;
  g.font = font;
  g.fillStyle = 'rgba(20,24,32,0.75)';
  g.fillRect(0, 0, w, 64);
  g.fillStyle = color;
  g.fillRect(0, 0, 8, 64);
  g.fillStyle = '#eef2f7';
  g.textBaseline = 'middle';
  g.fillText(text, 18, 34);
  const tex = new THREE.CanvasTexture(c);
  tex.colorSpace = THREE.SRGBColorSpace;
  const s = new THREE.Sprite(new THREE.SpriteMaterial({ map: tex, depthTest: false, sizeAttenuation: false }));
  s.renderOrder = 20;
  // a constant size on screen: 2.6 % of the view's height
  s.scale.set(0.026 * (w / 64), 0.026, 1);
  return s;
}

export class Viewer {
  constructor(root, header, data, params) {
    this.h = header;
    this.scene = header.scene;
    this.data = data;
    this.runs = data.runs;
    this.n = header.frames;
    if (!(this.n > 0)) throw new Error('no frame was recorded (every run stopped before its first sample)');
    this.dof = header.scene.dof;
    this.frame = 0;
    this.playing = false;
    this.speed = 1;
    this.mag = 200;
    this.trail = 1;
    this.half = 1;
    this.mode = this.runs.length > 1 ? 'overlay' : 'side';
    this.source = 'measured';
    this.focus = 0;
    this.visible = this.runs.map(() => true);
    this.view = 'iso';
    this.dirty = true;
    this.readySet = false;
    this.tmp = { x: new Float64Array(4), xd: new Float64Array(4), xa: new Float64Array(4), q: new Float64Array(4), qg: new Float64Array(4), c: [0, 0, 0] };
    this.runs.forEach((r, i) => (r.color = /^#[0-9a-f]{6}$/i.test(r.color || '') ? r.color : PALETTE[i % PALETTE.length]));
    this.applyParams(params, true);
    this.buildDom(root);
    this.buildThree();
    this.computeScale();
    this.checkGeometry();
    this.setFrame(this.frame);
    this.fitCamera();
    window.addEventListener('resize', () => this.resize());
    window.addEventListener('hashchange', () => {
      this.applyParams(parseHash(location.hash), false);
      this.syncControls();
      this.setFrame(this.frame);
    });
    window.addEventListener('keydown', (e) => this.key(e));
    this.resize();
    this.last = performance.now();
    requestAnimationFrame((t) => this.loop(t));
  }

  applyParams(p, initial) {
    const n = this.n;
    if (p.frame !== undefined) this.frame = Math.round(p.frame);
    else if (p.t !== undefined) this.frame = Math.round((p.t - this.data.t.at(0, 0)) * this.h.rate_hz);
    this.frame = Math.max(0, Math.min(n - 1, this.frame));
    if (p.mag !== undefined && p.mag >= 1) this.mag = Math.min(1e5, p.mag);
    if (p.focus !== undefined && p.focus >= 0 && p.focus < this.runs.length) this.focus = Math.floor(p.focus);
    if (p.speed !== undefined && p.speed > 0) this.speed = p.speed;
    if (p.window !== undefined && p.window > 0) this.half = p.window;
    if (p.trail !== undefined && p.trail >= 0) this.trail = Math.min(10, p.trail);
    if (p.mode === 'side' || p.mode === 'overlay') this.mode = p.mode;
    if (p.view && ['iso', 'front', 'side', 'top'].includes(p.view)) this.view = p.view;
    this.zoom = p.zoom !== undefined && p.zoom > 0 ? p.zoom : 1;
    this.target = p.target === 'tool' ? 'tool' : 'robot';
    if (initial && p.play) this.playing = true;
    if (!initial && this.three) {
      this.applyMode();
      this.fitCamera();
    }
  }

  // ---------------------------------------------------------------- DOM

  buildDom(root) {
    const h = this.h;
    root.textContent = '';
    const app = el('div', { class: 'pkm-app' });
    root.append(app);
    const stats = this.runs.length === 1 ? '1 run' : `${this.runs.length} runs`;
    app.append(
      el(
        'div',
        { class: 'pkm-head' },
        el('h1', {}, `${h.title}`, el('span', { class: 'pkm-desc', text: h.description })),
        el('div', { class: 'pkm-source', text: `${h.scene.name} (${h.scene.dof} legs) · ${stats} · ${h.source}` }),
      ),
    );
    this.viewEl = el('div', { class: 'pkm-view' });
    this.timeHud = el('div', { class: 'pkm-time' });
    this.hintHud = el('div', { class: 'pkm-hint' });
    this.viewEl.append(el('div', { class: 'pkm-hud' }, this.timeHud, this.hintHud));
    this.scaleTicks = el('div', { class: 'pkm-ticks' });
    this.scaleTitle = el('div');
    const grad = STOPS.map((s) => `rgb(${s.map((v) => Math.round(v * 255)).join(',')})`).join(',');
    // overlaid runs: each label in a column beside the tool points, joined to its point by a
    // leader line (laid out on the screen at every drawing, so that no two labels overlap)
    this.leaders = el('canvas', { class: 'pkm-leaders' });
    this.labelLayer = el('div', { class: 'pkm-labels' });
    this.labelEls = this.runs.map((r) => el('div', { class: 'pkm-label', style: `border-left-color:${r.color}`, text: r.label }));
    this.labelLayer.append(...this.labelEls);
    this.viewEl.append(this.leaders, this.labelLayer);
    this.viewEl.append(el('div', { class: 'pkm-scale' }, this.scaleTitle, el('div', { class: 'pkm-bar', style: `background: linear-gradient(to right, ${grad})` }), this.scaleTicks));
    app.append(this.viewEl);

    // side panel
    const side = el('div', { class: 'pkm-side' });
    app.append(side);
    side.append(el('h2', { text: 'Runs' }));
    this.runRows = this.runs.map((r, i) => {
      const box = el('input', { type: 'checkbox' });
      box.checked = true;
      box.addEventListener('click', (e) => e.stopPropagation());
      box.addEventListener('change', () => {
        this.visible[i] = box.checked;
        this.applyMode();
        this.redraw();
      });
      const m = r.metrics;
      const parts = [];
      if (m) {
        parts.push(`RMSE_c ${m.rmse_c_mm.toFixed(4)} mm`);
        if (this.dof === 4) parts.push(`RMSE_r ${m.rmse_r_deg.toFixed(4)}°`);
        parts.push(`max |τ| ${m.max_tau.toFixed(2)} N·m`);
      }
      parts.push(`${r.frames} frames`);
      const row = el(
        'div',
        { class: 'pkm-run', onclick: () => this.setFocus(i) },
        box,
        el('span', { class: 'pkm-swatch', style: `background:${r.color}` }),
        el('span', { class: 'pkm-name' }, r.label, el('span', { class: 'pkm-law', text: ` ${r.law}` })),
        el('span', { class: 'pkm-stats', text: parts.join(' · ') }),
        r.completed ? null : el('span', { class: 'pkm-bad', text: r.outcome }),
      );
      side.append(row);
      return { row, box };
    });

    side.append(el('h2', { text: 'View' }));
    const row = (label, ...c) => el('div', { class: 'pkm-row' }, el('label', { text: label }), ...c);
    this.modeSel = el('select', {}, el('option', { value: 'overlay', text: 'overlaid ghosts' }), el('option', { value: 'side', text: 'side by side' }));
    this.modeSel.addEventListener('change', () => {
      this.mode = this.modeSel.value;
      this.applyMode();
      this.fitCamera();
      this.redraw();
    });
    side.append(row('runs', this.modeSel));
    this.viewSel = el('select', {}, ...['iso', 'front', 'side', 'top'].map((v) => el('option', { value: v, text: v })));
    this.viewSel.addEventListener('change', () => {
      this.view = this.viewSel.value;
      this.fitCamera();
    });
    side.append(row('camera', this.viewSel, el('button', {
          text: 'reset',
          onclick: () => {
            this.zoom = 1;
            this.target = 'robot';
            this.fitCamera();
          },
        })));
    this.magIn = el('input', { type: 'range', min: '0', max: '3.5', step: '0.01' });
    this.magVal = el('span', { class: 'pkm-val' });
    this.magIn.addEventListener('input', () => {
      this.mag = Math.pow(10, Number(this.magIn.value));
      this.syncControls();
      this.redraw();
    });
    side.append(row('error ×', this.magIn, this.magVal));
    this.trailIn = el('input', { type: 'range', min: '0', max: '10', step: '0.1' });
    this.trailVal = el('span', { class: 'pkm-val' });
    this.trailIn.addEventListener('input', () => {
      this.trail = Number(this.trailIn.value);
      this.syncControls();
      this.redraw();
    });
    side.append(row('trail', this.trailIn, this.trailVal));
    const hasTrue = this.runs.some((r) => r.has_true_pose);
    this.srcSel = el('select', {}, el('option', { value: 'measured', text: 'measured (FK of q)' }), hasTrue ? el('option', { value: 'true', text: 'true pose' }) : null);
    this.srcSel.addEventListener('change', () => {
      this.source = this.srcSel.value;
      this.computeScale();
      this.redraw();
    });
    side.append(row('error from', this.srcSel));
    this.winSel = el('select', {}, ...WINDOWS.map(([t, v]) => el('option', { value: String(v), text: t })));
    this.winSel.addEventListener('change', () => {
      this.half = Number(this.winSel.value);
      this.drawPlots();
    });
    side.append(row('plot window', this.winSel));
    side.append(
      el('div', {
        class: 'pkm-stats',
        style: 'color:#8d97a8;font-size:11px;margin-top:8px',
        text: 'Drag to orbit, right-drag to pan, wheel to zoom. Space: play/pause; ←/→: one frame (Shift: 10). Overlaid: the reference robot at X_d, each run a ghost at its error magnified. Side by side: each run at its measured pose. Markers: desired (white) and actual tool point with the error magnified; trail coloured by the error.',
      }),
    );

    // timeline
    this.playBtn = el('button', { text: '▶', onclick: () => this.togglePlay() });
    this.speedSel = el('select', {}, ...SPEEDS.map((s) => el('option', { value: String(s), text: `${s}×` })));
    this.speedSel.addEventListener('change', () => {
      this.speed = Number(this.speedSel.value);
      this.syncClock();
    });
    this.slider = el('input', { type: 'range', min: '0', max: String(this.n - 1), step: '1' });
    this.slider.addEventListener('input', () => {
      this.playing = false;
      this.setFrame(Number(this.slider.value));
    });
    this.clock = el('span', { class: 'pkm-clock' });
    app.append(
      el(
        'div',
        { class: 'pkm-time-row' },
        el('button', { text: '|◀', title: 'first frame', onclick: () => this.setFrame(0) }),
        el('button', { text: '◀', title: 'previous frame', onclick: () => this.step(-1) }),
        this.playBtn,
        el('button', { text: '▶|', title: 'next frame', onclick: () => this.step(1) }),
        this.speedSel,
        this.slider,
        this.clock,
        el('button', { text: 'link', title: 'put this frame and these settings in the address', onclick: () => this.link() }),
      ),
    );

    // plots
    const plots = el('div', { class: 'pkm-plots' });
    app.append(plots);
    // each plot: its canvas and, below it, its legend as text (every series it draws)
    const plot = (name, title, unit) => {
      const c = el('canvas');
      const legend = el('div', { class: 'pkm-legend', 'data-plot': name });
      plots.append(el('div', { class: 'pkm-plot' }, c, legend));
      return new Plot(c, title, unit, legend);
    };
    this.plots = {
      pos: plot('pos', 'Cartesian error', 'mm'),
      rot: this.dof === 4 ? plot('rot', 'rotation error', 'deg') : null,
      tau: plot('tau', 'torques', 'N·m'),
      all: plot('all', '‖position error‖, every run', 'mm'),
    };
    this.syncControls();
  }

  syncControls() {
    this.modeSel.value = this.mode;
    this.viewSel.value = this.view;
    this.magIn.value = String(Math.log10(this.mag));
    this.magVal.textContent = `${this.mag >= 100 ? Math.round(this.mag) : this.mag.toFixed(1)}`;
    this.trailIn.value = String(this.trail);
    this.trailVal.textContent = `${this.trail.toFixed(1)} s`;
    this.srcSel.value = this.source;
    const w = WINDOWS.find(([, v]) => v === this.half);
    if (w) this.winSel.value = String(w[1]);
    const sp = SPEEDS.includes(this.speed) ? this.speed : 1;
    this.speedSel.value = String(sp);
    this.speed = sp;
    this.runRows.forEach((r, i) => {
      r.row.classList.toggle('pkm-focus', i === this.focus);
      r.box.checked = this.visible[i];
    });
    this.playBtn.textContent = this.playing ? '❚❚' : '▶';
    if (this.markers) this.updateHint();
  }

  // ---------------------------------------------------------------- 3D

  buildThree() {
    const s = this.scene;
    const d = s.display;
    let renderer;
    try {
      renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    } catch (e) {
      throw new Error(`WebGL is not available in this browser (${e.message || e})`);
    }
    this.renderer = renderer;
    renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.viewEl.prepend(renderer.domElement);
    const world = (this.world = new THREE.Scene());
    world.background = new THREE.Color(0x1b2029);
    const camera = (this.camera = new THREE.PerspectiveCamera(35, 1, 0.002, 100));
    camera.up.set(0, 0, 1);
    this.controls = new OrbitControls(camera, renderer.domElement);
    this.controls.enableDamping = false;
    this.controls.addEventListener('change', () => (this.dirty = true));
    world.add(new THREE.HemisphereLight(0xdfe8ff, 0x30343c, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 2.2);
    sun.position.set(1.5, -2, 3);
    world.add(sun);
    const fill = new THREE.DirectionalLight(0xffffff, 0.6);
    fill.position.set(-2, 1.5, -1);
    world.add(fill);

    const nRuns = this.runs.length;
    // Layout of the side-by-side mode: a row up to four runs, else a grid.
    const cols = Math.min(nRuns, 4);
    const rows = Math.ceil(nRuns / cols);
    // one robot's footprint: its base, or its arms stretched out
    const reach = Math.max(d.base_radius, ...s.legs.map((l) => Math.hypot(l.pivot[0], l.pivot[1]) + 1.1 * s.rear_arm));
    const pitch = 2.15 * reach;
    this.offsets = this.runs.map((_, i) => {
      const c = i % cols;
      const r = Math.floor(i / cols);
      return new THREE.Vector3((c - (cols - 1) / 2) * pitch, ((rows - 1) / 2 - r) * pitch * 1.1, 0);
    });
    this.footprint = { cols, rows, pitch };

    // Shared geometry: the desired path and the working box.
    const xd = this.data.xd;
    const pathPts = new Float32Array(3 * this.n);
    for (let k = 0; k < this.n; k++) for (let c = 0; c < 3; c++) pathPts[3 * k + c] = xd.at(c, k);
    const pathGeom = new THREE.BufferGeometry();
    pathGeom.setAttribute('position', new THREE.BufferAttribute(pathPts, 3));
    const pathMat = new THREE.LineBasicMaterial({ color: 0x9fb0c8, transparent: true, opacity: 0.55 });
    const wmin = s.workspace_min;
    const wmax = s.workspace_max;
    const boxGeom = new THREE.EdgesGeometry(new THREE.BoxGeometry(wmax[0] - wmin[0], wmax[1] - wmin[1], wmax[2] - wmin[2]));
    const boxMat = new THREE.LineBasicMaterial({ color: 0xc8b46a, transparent: true, opacity: 0.45 });
    const decor = (group) => {
      const path = new THREE.Line(pathGeom, pathMat);
      path.frustumCulled = false;
      group.add(path);
      const box = new THREE.LineSegments(boxGeom, boxMat);
      box.position.set((wmin[0] + wmax[0]) / 2, (wmin[1] + wmax[1]) / 2, (wmin[2] + wmax[2]) / 2);
      group.add(box);
    };

    // Floor grid below the working box.
    const floorZ = wmin[2] - d.tool_length - 0.15 * s.forearm;
    const extent = Math.max(cols, rows) * pitch + 2 * d.base_radius;
    const step = niceCeil(extent / 16);
    const grid = new THREE.GridHelper(Math.ceil(extent / step) * step, Math.ceil(extent / step), 0x3a4252, 0x2a303c);
    grid.rotation.x = Math.PI / 2;
    grid.position.z = floorZ;
    world.add(grid);
    this.floorZ = floorZ;

    // Side by side: one opaque robot per run with its markers, its path and its label.
    this.sideGroups = this.runs.map((r, i) => {
      const g = new THREE.Group();
      g.position.copy(this.offsets[i]);
      const robot = new RobotView(s);
      g.add(robot.group);
      decor(g);
      const label = textSprite(r.label, r.color);
      label.position.set(0, 0, d.base_z + d.plate_thickness + 0.3 * s.rear_arm);
      g.add(label);
      world.add(g);
      return { group: g, robot };
    });
    // Overlaid: the reference robot at X_d and one ghost per run at its magnified pose.
    this.overlay = new THREE.Group();
    world.add(this.overlay);
    this.reference = new RobotView(s);
    this.overlay.add(this.reference.group);
    decor(this.overlay);
    this.ghosts = this.runs.map((r) => {
      const ghost = new RobotView(s, new THREE.Color(r.color), 0.3);
      this.overlay.add(ghost.group);
      return ghost;
    });

    // Markers of each run, drawn over everything.
    const marker = (color, radius) =>
      new THREE.Mesh(new THREE.SphereGeometry(radius, 20, 14), new THREE.MeshBasicMaterial({ color, depthTest: false, transparent: true }));
    const maxTrail = Math.ceil(10 * this.h.rate_hz) + 2;
    this.markers = this.runs.map((r) => {
      const g = new THREE.Group();
      g.renderOrder = 10;
      const desired = marker(0xffffff, d.joint_radius * 0.8);
      const actual = marker(new THREE.Color(r.color), d.joint_radius * 1.0);
      const segGeom = new THREE.BufferGeometry();
      segGeom.setAttribute('position', new THREE.BufferAttribute(new Float32Array(6), 3));
      const seg = new THREE.Line(segGeom, new THREE.LineBasicMaterial({ color: 0xffffff, depthTest: false, transparent: true }));
      seg.frustumCulled = false;
      const trailGeom = new LineGeometry();
      const zeros = new Float32Array(3 * maxTrail);
      trailGeom.setPositions(zeros);
      trailGeom.setColors(zeros);
      const trailMat = new LineMaterial({ linewidth: 3, vertexColors: true, depthTest: false, transparent: true, worldUnits: false });
      const trail = new Line2(trailGeom, trailMat);
      trail.frustumCulled = false;
      desired.renderOrder = actual.renderOrder = seg.renderOrder = trail.renderOrder = 10;
      g.add(trail, seg, desired, actual);
      let needles = null;
      if (this.dof === 4) {
        const nGeom = () => {
          const b = new THREE.BufferGeometry();
          b.setAttribute('position', new THREE.BufferAttribute(new Float32Array(6), 3));
          return b;
        };
        const nd = new THREE.Line(nGeom(), new THREE.LineBasicMaterial({ color: 0xffffff, depthTest: false, transparent: true }));
        const na = new THREE.Line(nGeom(), new THREE.LineBasicMaterial({ color: new THREE.Color(r.color), depthTest: false, transparent: true }));
        nd.frustumCulled = na.frustumCulled = false;
        nd.renderOrder = na.renderOrder = 11;
        g.add(nd, na);
        needles = { nd, na };
      }
      world.add(g);
      return { group: g, desired, actual, seg, trail, trailMat, needles, maxTrail };
    });
    this.three = true;
    this.applyMode();
  }

  applyMode() {
    const side = this.mode === 'side';
    this.sideGroups.forEach((g, i) => (g.group.visible = side && this.visible[i]));
    this.overlay.visible = !side;
    this.ghosts.forEach((g, i) => g.setVisible(this.visible[i]));
    this.markers.forEach((m, i) => {
      m.group.visible = this.visible[i];
      m.group.position.copy(side ? this.offsets[i] : new THREE.Vector3());
    });
    this.dirty = true;
    if (this.timeHud) this.updateHint();
  }

  updateHint() {
    const m = this.mag >= 100 ? Math.round(this.mag) : this.mag.toFixed(1);
    const um = 1000 / this.mag;
    const what = this.mode === 'side' ? 'side by side, each run at its measured pose' : 'ghosts at X_d + ' + m + ' × error, reference robot at X_d';
    const hidden = this.mode === 'side' ? [] : this.runs.filter((r, i) => this.visible[i] && this.ghostHidden && this.ghostHidden[i]).map((r) => r.label);
    this.hintHud.textContent =
      `${what} · markers: error × ${m} (1 mm shown = ${um >= 1 ? um.toFixed(um >= 10 ? 0 : 1) + ' µm' : (um * 1000).toFixed(0) + ' nm'})` +
      (hidden.length ? ` · out of reach at this magnification, ghost hidden: ${hidden.join(', ')}` : '');
  }

  computeScale() {
    const vals = [];
    for (const r of this.runs) {
      const sig = this.source === 'true' && r.has_true_pose ? r.xt : r.xm;
      const stride = Math.max(1, Math.floor(r.frames / 4000));
      for (let k = 0; k < r.frames; k += stride) {
        let s2 = 0;
        for (let c = 0; c < 3; c++) {
          const e = sig.at(c, k) - this.data.xd.at(c, k);
          s2 += e * e;
        }
        vals.push(Math.sqrt(s2) * 1000);
      }
    }
    this.scaleMax = niceCeil(percentile(vals, 0.99));
    this.scaleTitle.textContent = `trail: ‖position error‖ (${this.source === 'true' ? 'true' : 'measured'}) [mm]`;
    this.scaleTicks.textContent = '';
    for (let i = 0; i <= 4; i++) this.scaleTicks.append(el('span', { text: String(+((this.scaleMax * i) / 4).toPrecision(3)) }));
  }

  /**
   * Structural checks of the drawing against the recorded data, reported on the document:
   * the forearm length |B_i − C_i| from the recorded joints and measured poses (loop closure,
   * data-closure-error-m) and the inverse model of the measured pose against the recorded
   * joints (data-ik-error-rad). Both are at f32 rounding when the drawing follows the model.
   */
  checkGeometry() {
    const s = this.scene;
    const B = new THREE.Vector3();
    const C = new THREE.Vector3();
    const x = new Float64Array(4);
    const q = new Float64Array(4);
    const qi = new Float64Array(4);
    let closure = 0;
    let ik = 0;
    for (const r of this.runs) {
      if (r.joints !== 'measured') continue;
      for (let k = 0; k < r.frames; k++) {
        r.xm.row(k, x);
        r.q.row(k, q);
        for (let i = 0; i < s.legs.length; i++) {
          elbow(s, s.legs[i], q[i], B);
          platePoint(s, s.legs[i], x, C);
          closure = Math.max(closure, Math.abs(B.distanceTo(C) - s.forearm));
        }
        if (inverse(s, x, qi)) for (let i = 0; i < s.legs.length; i++) ik = Math.max(ik, Math.abs(qi[i] - q[i]));
        else ik = Infinity;
      }
    }
    const ds = document.documentElement.dataset;
    ds.closureErrorM = closure.toExponential(3);
    ds.ikErrorRad = ik.toExponential(3);
    ds.runs = String(this.runs.length);
    ds.frames = String(this.n);
    ds.dof = String(this.dof);
  }

  actual(r, k, out) {
    const sig = this.source === 'true' && r.has_true_pose ? r.xt : r.xm;
    return sig.row(k, out);
  }

  setFocus(i) {
    this.focus = i;
    this.syncControls();
    this.redraw();
  }

  setFrame(k) {
    this.frame = Math.max(0, Math.min(this.n - 1, Math.round(k)));
    this.redraw();
    if (!this.playing) this.syncClock();
  }

  step(dk) {
    this.playing = false;
    this.syncControls();
    this.setFrame(this.frame + dk);
  }

  togglePlay() {
    if (!this.playing && this.frame >= this.n - 1) this.frame = 0;
    this.playing = !this.playing;
    this.syncClock();
    this.syncControls();
  }

  syncClock() {
    this.clockT = this.data.t.at(0, this.frame);
    this.last = performance.now();
  }

  key(e) {
    if (e.target && (e.target.tagName === 'SELECT' || e.target.tagName === 'INPUT') && e.key !== ' ') return;
    if (e.key === ' ') {
      e.preventDefault();
      this.togglePlay();
    } else if (e.key === 'ArrowLeft' || e.key === 'ArrowRight') {
      e.preventDefault();
      this.step((e.key === 'ArrowLeft' ? -1 : 1) * (e.shiftKey ? 10 : 1));
    } else if (e.key === 'Home') this.setFrame(0);
    else if (e.key === 'End') this.setFrame(this.n - 1);
  }

  link() {
    const p = new URLSearchParams({
      frame: String(this.frame),
      mode: this.mode,
      mag: String(+this.mag.toPrecision(4)),
      focus: String(this.focus),
      view: this.view,
    });
    location.replace('#' + p.toString());
  }

  redraw() {
    this.updateScene();
    this.drawPlots();
    this.updateClock();
    this.dirty = true;
  }

  updateClock() {
    const t = this.data.t.at(0, this.frame);
    const tEnd = this.data.t.at(0, this.n - 1);
    this.slider.value = String(this.frame);
    this.clock.textContent = `t = ${t.toFixed(2)} s / ${tEnd.toFixed(2)} s · frame ${this.frame}`;
    const stopped = this.runs.filter((r, i) => this.visible[i] && this.frame >= r.frames).map((r) => r.label);
    this.timeHud.textContent = `t = ${t.toFixed(2)} s` + (stopped.length ? ` · stopped: ${stopped.join(', ')}` : '');
  }

  updateScene() {
    const k = this.frame;
    const s = this.scene;
    const n = this.dof;
    const { xd, xa, q, c } = this.tmp;
    const mag = this.mag;
    this.data.xd.row(k, xd);
    if (inverse(s, xd, q)) this.reference.setPose(xd, q);
    const trailFrames = Math.round(this.trail * this.h.rate_hz);
    const needleLen = 2.6 * s.display.hub_radius;
    const xdk = this.data.xd;
    if (!this.ghostHidden) this.ghostHidden = this.runs.map(() => false);
    this.runs.forEach((r, i) => {
      if (r.frames === 0) {
        // stopped before its first sample: nothing to draw
        this.sideGroups[i].robot.setVisible(false);
        this.ghosts[i].setVisible(false);
        this.markers[i].group.visible = false;
        return;
      }
      const kk = Math.min(k, r.frames - 1);
      r.xm.row(kk, xa);
      r.q.row(kk, q);
      this.sideGroups[i].robot.setPose(xa, q);
      this.data.xd.row(kk, xd);
      this.actual(r, kk, xa);
      // ghost at the magnified pose
      const xg = this.tmp.x;
      for (let j = 0; j < n; j++) xg[j] = xd[j] + mag * (xa[j] - xd[j]);
      const qg = this.tmp.qg;
      const ok = inverse(s, xg, qg);
      this.ghosts[i].setVisible(this.visible[i] && ok);
      this.ghostHidden[i] = !ok;
      if (ok) this.ghosts[i].setPose(xg, qg);
      // markers
      const m = this.markers[i];
      m.desired.position.set(xd[0], xd[1], xd[2]);
      m.actual.position.set(xg[0], xg[1], xg[2]);
      const sp = m.seg.geometry.attributes.position;
      sp.setXYZ(0, xd[0], xd[1], xd[2]);
      sp.setXYZ(1, xg[0], xg[1], xg[2]);
      sp.needsUpdate = true;
      if (m.needles) {
        const set = (line, a) => {
          const p = line.geometry.attributes.position;
          p.setXYZ(0, xd[0], xd[1], xd[2]);
          p.setXYZ(1, xd[0] + needleLen * Math.cos(a), xd[1] + needleLen * Math.sin(a), xd[2]);
          p.needsUpdate = true;
        };
        set(m.needles.nd, xd[3]);
        set(m.needles.na, xg[3]);
      }
      // trail: the magnified tool point over the last `trail` seconds, coloured by the error
      const k0 = Math.max(0, kk - Math.min(trailFrames, m.maxTrail - 1));
      const cnt = kk - k0 + 1;
      const geo = m.trail.geometry;
      const pos = geo.attributes.instanceStart.data;
      const col = geo.attributes.instanceColorStart.data;
      const pa = pos.array;
      const ca = col.array;
      let prev = null;
      let prevC = null;
      const sig = this.source === 'true' && r.has_true_pose ? r.xt : r.xm;
      const focusColor = new THREE.Color(r.color);
      const byError = this.mode === 'side' || i === this.focus;
      for (let j = 0; j < cnt; j++) {
        const kj = k0 + j;
        let e2 = 0;
        const p = [0, 0, 0];
        for (let a = 0; a < 3; a++) {
          const dj = xdk.at(a, kj);
          const e = sig.at(a, kj) - dj;
          e2 += e * e;
          p[a] = dj + mag * e;
        }
        if (byError) colormap((Math.sqrt(e2) * 1000) / this.scaleMax, c);
        else {
          c[0] = focusColor.r;
          c[1] = focusColor.g;
          c[2] = focusColor.b;
        }
        if (prev) {
          const o = 6 * (j - 1);
          pa.set(prev, o);
          pa.set(p, o + 3);
          ca.set(prevC, o);
          ca.set(c, o + 3);
        }
        prev = p;
        prevC = [c[0], c[1], c[2]];
      }
      geo.instanceCount = Math.max(0, cnt - 1);
      pos.needsUpdate = true;
      col.needsUpdate = true;
      m.trail.visible = cnt > 1 && this.trail > 0;
    });
    this.updateHint();
    this.dirty = true;
  }

  drawPlots() {
    const r = this.runs[this.focus];
    const t = this.data.t;
    const xd = this.data.xd;
    const k = this.frame;
    const sig = this.source === 'true' && r.has_true_pose ? r.xt : r.xm;
    const names = ['x', 'y', 'z'];
    this.plots.pos.title = `Cartesian error, ${r.label}`;
    this.plots.pos.draw(
      t,
      names.map((nm, c) => ({ label: `e_${nm}`, color: AXIS_COLORS[c], frames: r.frames, value: (i) => (sig.at(c, i) - xd.at(c, i)) * 1000 })),
      k,
      this.half,
    );
    if (this.plots.rot) {
      this.plots.rot.title = `rotation error, ${r.label}`;
      this.plots.rot.draw(t, [{ label: 'e_α', color: AXIS_COLORS[3], frames: r.frames, value: (i) => ((sig.at(3, i) - xd.at(3, i)) * 180) / Math.PI }], k, this.half);
    }
    this.plots.tau.title = `torques, ${r.label}`;
    this.plots.tau.draw(
      t,
      r.tau.cols > 0 ? Array.from({ length: this.dof }, (_, j) => ({ label: `τ${j + 1}`, color: AXIS_COLORS[j % AXIS_COLORS.length], frames: r.frames, value: (i) => r.tau.at(j, i) })) : [],
      k,
      this.half,
    );
    this.plots.all.draw(
      t,
      this.runs
        .filter((_, i) => this.visible[i])
        .map((rr) => {
          const sg = this.source === 'true' && rr.has_true_pose ? rr.xt : rr.xm;
          return {
            label: rr.label,
            color: rr.color,
            frames: rr.frames,
            value: (i) => 1000 * Math.hypot(sg.at(0, i) - xd.at(0, i), sg.at(1, i) - xd.at(1, i), sg.at(2, i) - xd.at(2, i)),
          };
        }),
      k,
      this.half,
    );
  }

  /**
   * Places the overlaid runs' labels: projected tool points, labels in a column to their right
   * (left when there is no room), in the points' vertical order, pushed apart so that none
   * overlaps another, kept inside the view; a leader line joins each label to its point. Each
   * label's box is written on it (`data-box="x,y,w,h"`, px in the view) for scripts.
   */
  layoutLabels() {
    const W = this.viewEl.clientWidth;
    const H = this.viewEl.clientHeight;
    const c = this.leaders;
    const dpr = window.devicePixelRatio || 1;
    if (c.width !== Math.round(W * dpr) || c.height !== Math.round(H * dpr)) {
      c.width = Math.round(W * dpr);
      c.height = Math.round(H * dpr);
    }
    const g = c.getContext('2d');
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, W, H);
    const show = this.mode !== 'side';
    this.labelLayer.style.display = show ? '' : 'none';
    this.labelLayer.dataset.view = `${W},${H}`;
    if (!show) return;
    const v = new THREE.Vector3();
    const items = [];
    this.runs.forEach((r, i) => {
      const lab = this.labelEls[i];
      const on = this.visible[i] && r.frames > 0;
      lab.style.display = on ? '' : 'none';
      if (!on) {
        delete lab.dataset.box;
        return;
      }
      this.markers[i].actual.getWorldPosition(v).project(this.camera);
      const ax = Math.min(W, Math.max(0, ((v.x + 1) / 2) * W));
      const ay = Math.min(H, Math.max(0, ((1 - v.y) / 2) * H));
      items.push({ r, lab, ax, ay, w: lab.offsetWidth, h: lab.offsetHeight });
    });
    if (items.length === 0) return;
    const gap = 3;
    const top = 44; // below the time and the hint
    const bottom = H - 52; // above the colour scale
    const wmax = Math.max(...items.map((it) => it.w));
    const maxX = Math.max(...items.map((it) => it.ax));
    const minX = Math.min(...items.map((it) => it.ax));
    let right = true;
    let x = maxX + 40;
    if (x + wmax > W - 6) {
      right = false;
      x = minX - 40 - wmax;
      if (x < 6) x = W - 6 - wmax;
    }
    items.sort((a, b) => a.ay - b.ay);
    let y = top;
    for (const it of items) {
      it.y = Math.max(it.ay - it.h / 2, y);
      y = it.y + it.h + gap;
    }
    const over = y - gap - bottom;
    if (over > 0) {
      // push the column up, never above the top
      let limit = top;
      for (const it of items) {
        it.y = Math.max(limit, it.y - over);
        limit = it.y + it.h + gap;
      }
    }
    g.lineWidth = 1;
    for (const it of items) {
      const lx = right ? x : x + wmax - it.w;
      it.lab.style.left = `${Math.round(lx)}px`;
      it.lab.style.top = `${Math.round(it.y)}px`;
      it.lab.dataset.box = `${Math.round(lx)},${Math.round(it.y)},${it.w},${it.h}`;
      g.strokeStyle = it.r.color;
      g.beginPath();
      g.moveTo(it.ax, it.ay);
      g.lineTo(right ? lx : lx + it.w, it.y + it.h / 2);
      g.stroke();
    }
  }

  fitCamera() {
    const s = this.scene;
    const d = s.display;
    const side = this.mode === 'side';
    const { cols, rows, pitch } = this.footprint;
    const w = (side ? (cols - 1) * pitch : 0) + 2 * d.base_radius;
    const dep = (side ? (rows - 1) * pitch * 1.1 : 0) + 2 * d.base_radius;
    // (the arms reach beyond the base: the fit keeps a margin)
    const zTop = d.base_z + d.plate_thickness;
    const zBot = s.workspace_min[2] - d.tool_length;
    const centre = new THREE.Vector3(0, 0, (zTop + zBot) / 2);
    if (this.target === 'tool' && this.runs[this.focus].frames > 0) {
      // the focused run's tool point (side by side: in its own place)
      const x = this.data.runs[this.focus].xm.row(Math.min(this.frame, this.runs[this.focus].frames - 1), [0, 0, 0, 0]);
      centre.set(x[0], x[1], x[2]);
      if (side) centre.add(this.offsets[this.focus]);
    }
    const radius = 0.5 * Math.hypot(w, dep, zTop - zBot);
    const dirs = { iso: [0.95, -1.6, 0.55], front: [0, -1, 0.04], side: [1, 0, 0.04], top: [0, -0.02, 1] };
    const dir = new THREE.Vector3(...dirs[this.view]).normalize();
    const fov = (this.camera.fov * Math.PI) / 180;
    const dist = ((radius / Math.sin(fov / 2)) * (side ? 0.68 : 0.85)) / this.zoom;
    this.camera.position.copy(centre).addScaledVector(dir, dist);
    this.camera.near = dist / 200;
    this.camera.far = dist * 20;
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(centre);
    this.controls.update();
    this.dirty = true;
  }

  resize() {
    const w = this.viewEl.clientWidth || 800;
    const h = this.viewEl.clientHeight || 500;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    for (const m of this.markers) m.trailMat.resolution.set(w, h);
    this.drawPlots();
    this.dirty = true;
  }

  loop(now) {
    requestAnimationFrame((t) => this.loop(t));
    if (this.playing) {
      const dt = Math.min(0.25, (now - this.last) / 1000);
      this.last = now;
      this.clockT += dt * this.speed;
      const t0 = this.data.t.at(0, 0);
      let k = Math.round((this.clockT - t0) * this.h.rate_hz);
      if (k >= this.n - 1) {
        k = this.n - 1;
        this.playing = false;
        this.syncControls();
      }
      if (k !== this.frame) {
        this.frame = k;
        this.redraw();
      }
    } else {
      this.last = now;
    }
    if (this.dirty) this.render();
  }

  render() {
    this.dirty = false;
    this.renderer.render(this.world, this.camera);
    this.layoutLabels();
    const ds = document.documentElement.dataset;
    ds.frame = String(this.frame);
    if (!this.readySet) {
      this.readySet = true;
      ds.readyFrame = String(this.frame);
      ds.readyTime = this.data.t.at(0, this.frame).toFixed(4);
    }
  }
}
