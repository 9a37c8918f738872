// Entry point of the live page that `pkm ... --live` serves at its address: the robot moving
// in 3D (the replay's RobotView, built from the scene in the page's header), strip charts of
// the errors, torques, estimates and timing, the loop's state and counters, and the gains —
// sliders within the scenario's [tuning] bounds when the run was started with --tune. It is a
// Foxglove WebSocket client like any other (./live/client.js): everything but the drawing of
// the robot comes over the protocol.
//
// For the headless browser test the page reports itself on <html>: data-live-state
// (connecting, connected, closed), data-live-messages (messages received), data-live-cycle
// (the last cycle shown), data-live-tune (on, off), data-live-status (the last status message)
// and data-live-error (a page that cannot start).

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import css from './style.css';
import liveCss from './live.css';
import { LiveClient } from './live/client.js';
import { StripChart } from './live/strip.js';
import { RobotView } from './robot.js';

const JOINT_COLORS = ['#4e9af1', '#f28e2b', '#59c36a', '#e15759', '#b07aa1', '#edc948'];
const AXIS_COLORS = ['#ff6b5e', '#6fd36a', '#5aa0ff', '#e0c05a'];
const SPANS = [2, 5, 10, 30];
const RAD2DEG = 180 / Math.PI;
// the actual tool point is drawn at X_d + MAGNIFY (X − X_d): tracking errors of micrometres
const MAGNIFY = 200;

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'text') e.textContent = v;
    else if (k === 'class') e.className = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

const report = (key, value) => (document.documentElement.dataset[key] = String(value));

function fail(root, message) {
  report('liveError', message);
  root.textContent = '';
  root.append(el('p', { class: 'pkm-error', text: `The live page cannot start: ${message}` }));
}

const num = (v, digits = 3) => (typeof v === 'number' && Number.isFinite(v) ? v.toFixed(digits) : '—');

class LivePage {
  constructor(root, header) {
    this.h = header;
    this.scene = header.scene;
    this.dof = header.scene.dof;
    this.n = header.scene.legs.length;
    this.span = 10;
    this.latest = { joints: null, pose: null, timing: null, controller: null };
    this.params = new Map(); // name -> value in force
    this.bounds = null;
    this.tune = false;
    this.setId = 0;
    this.statusLog = [];
    this.messages = 0;
    this.buildDom(root);
    this.buildThree();
    this.buildCharts();
    report('liveState', 'connecting');
    report('liveMessages', 0);
    this.connect();
    window.addEventListener('resize', () => this.resize());
    this.resize();
    requestAnimationFrame(() => this.loop());
  }

  // ------------------------------------------------------------------ DOM

  buildDom(root) {
    root.textContent = '';
    const app = el('div', { class: 'pkm-app pkm-live' });
    root.append(app);
    this.stateEl = el('span', { class: 'pkm-state', text: 'connecting' });
    app.append(
      el(
        'div',
        { class: 'pkm-head' },
        el('h1', {}, this.h.title, el('span', { class: 'pkm-desc', text: 'live' }), this.stateEl),
        el('div', { class: 'pkm-source', text: `${this.scene.name} (${this.n} legs) · ${location.host}` }),
      ),
    );
    this.viewEl = el('div', { class: 'pkm-view' });
    this.timeHud = el('div', { class: 'pkm-time', text: 't = —' });
    this.viewEl.append(el('div', { class: 'pkm-hud' }, this.timeHud, el('div', { class: 'pkm-hint', text: 'Drag to orbit, right-drag to pan, wheel to zoom. Markers: desired tool point (white) and actual (red) with the error × 200.' })));
    app.append(this.viewEl);

    const side = el('div', { class: 'pkm-side' });
    app.append(side);
    side.append(el('h2', { text: 'Loop' }));
    this.loopEl = el('div', { class: 'pkm-counters' });
    side.append(this.loopEl);
    const spanSel = el('select', { 'aria-label': 'chart window' });
    for (const s of SPANS) {
      const o = el('option', { value: String(s), text: `last ${s} s` });
      if (s === this.span) o.selected = true;
      spanSel.append(o);
    }
    spanSel.addEventListener('change', () => (this.span = Number(spanSel.value)));
    side.append(el('div', { class: 'pkm-row' }, el('label', { text: 'charts' }), spanSel));
    side.append(el('h2', { text: 'Gains' }));
    this.gainsEl = el('div', { class: 'pkm-gains', text: 'waiting for the server' });
    side.append(this.gainsEl);
    this.statusEl = el('div', { class: 'pkm-status' });
    side.append(this.statusEl);

    this.plotsEl = el('div', { class: 'pkm-plots' });
    app.append(this.plotsEl);
  }

  chart(title, unit, series) {
    const canvas = el('canvas');
    const legend = el('div', { class: 'pkm-legend' });
    this.plotsEl.append(el('div', { class: 'pkm-plot' }, canvas, legend));
    const c = new StripChart(canvas, legend, title, unit, series);
    this.charts.push(c);
    return c;
  }

  buildCharts() {
    this.charts = [];
    const joints = (p) => Array.from({ length: this.n }, (_, i) => ({ label: `${p}${i + 1}`, color: JOINT_COLORS[i % JOINT_COLORS.length] }));
    this.cEq = this.chart('joint error q − q_d', 'deg', joints('e_q'));
    this.cTau = this.chart('torque command τ', 'N·m', joints('τ'));
    this.cEc = this.chart('tool position error X − X_d', 'mm', ['x', 'y', 'z'].map((a, i) => ({ label: `e_${a}`, color: AXIS_COLORS[i] })));
    if (this.dof === 4) this.cEa = this.chart('tool rotation error α − α_d', 'deg', [{ label: 'e_α', color: AXIS_COLORS[3] }]);
    this.cTiming = this.chart('timing', 'µs', [
      { label: 'compute', color: '#4e9af1' },
      { label: 'lateness', color: '#f28e2b' },
      { label: 'round trip', color: '#59c36a' },
    ]);
    this.cS = null; // sliding variable, made at its first value
    this.cTheta = null; // estimates, made at their first value
  }

  // ------------------------------------------------------------------ 3D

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
    world.add(new THREE.HemisphereLight(0xdfe8ff, 0x30343c, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 2.2);
    sun.position.set(1.5, -2, 3);
    world.add(sun);
    const fill = new THREE.DirectionalLight(0xffffff, 0.6);
    fill.position.set(-2, 1.5, -1);
    world.add(fill);
    const wmin = s.workspace_min;
    const wmax = s.workspace_max;
    const box = new THREE.LineSegments(
      new THREE.EdgesGeometry(new THREE.BoxGeometry(wmax[0] - wmin[0], wmax[1] - wmin[1], wmax[2] - wmin[2])),
      new THREE.LineBasicMaterial({ color: 0xc8b46a, transparent: true, opacity: 0.45 }),
    );
    box.position.set((wmin[0] + wmax[0]) / 2, (wmin[1] + wmax[1]) / 2, (wmin[2] + wmax[2]) / 2);
    world.add(box);
    const floorZ = wmin[2] - d.tool_length - 0.15 * s.forearm;
    const grid = new THREE.GridHelper(4 * d.base_radius + 2 * s.rear_arm, 16, 0x3a4252, 0x2a303c);
    grid.rotation.x = Math.PI / 2;
    grid.position.z = floorZ;
    world.add(grid);
    this.robot = new RobotView(s);
    world.add(this.robot.group);
    this.robot.setVisible(false);
    const marker = (color, radius) => {
      const m = new THREE.Mesh(new THREE.SphereGeometry(radius, 20, 14), new THREE.MeshBasicMaterial({ color, depthTest: false, transparent: true }));
      m.renderOrder = 10;
      world.add(m);
      return m;
    };
    this.desired = marker(0xffffff, d.joint_radius * 0.8);
    this.actual = marker(0xff5040, d.joint_radius);
    // camera: the robot from the front-left, above
    const reach = Math.max(d.base_radius, ...s.legs.map((l) => Math.hypot(l.pivot[0], l.pivot[1]) + s.rear_arm));
    const cz = (d.base_z + floorZ) / 2;
    this.controls.target.set(0, 0, cz);
    camera.position.set(2.4 * reach, -3.2 * reach, cz + 1.8 * reach);
    this.controls.update();
  }

  resize() {
    const w = this.viewEl.clientWidth;
    const h = this.viewEl.clientHeight;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / Math.max(1, h);
    this.camera.updateProjectionMatrix();
  }

  // ------------------------------------------------------------------ protocol

  connect() {
    const token = new URLSearchParams(location.search).get('token');
    const url = `ws://${location.host}/${token ? `?token=${encodeURIComponent(token)}` : ''}`;
    this.client = new LiveClient(url, {
      open: () => this.setState('connected'),
      close: (code, reason) => this.setState(`closed${reason ? `: ${reason}` : ''}`, 'closed'),
      info: (m) => this.serverInfo(m),
      message: (topic, msg) => this.message(topic, msg),
      parameters: (list) => this.parameterValues(list),
      status: (level, message) => this.status(level, message),
    });
    window.pkmLive = this;
  }

  setState(text, key = text) {
    this.stateEl.textContent = text;
    this.stateEl.dataset.state = key;
    report('liveState', key);
  }

  serverInfo(m) {
    const meta = m.metadata || {};
    this.tune = meta.tune === 'on';
    report('liveTune', this.tune ? 'on' : 'off');
    try {
      this.bounds = meta.tuning_bounds ? JSON.parse(meta.tuning_bounds) : null;
    } catch (_) {
      this.bounds = null;
    }
    this.client.getParameters([], 'initial');
    this.client.subscribeParameterUpdates([]);
  }

  message(topic, msg) {
    this.messages += 1;
    const t = msg.t;
    switch (topic) {
      case '/pkm/joints':
        this.latest.joints = msg;
        if (msg.e_q) this.cEq.push(t, msg.e_q.map((v) => (v === null ? null : v * RAD2DEG)));
        if (msg.tau) this.cTau.push(t, msg.tau);
        report('liveCycle', msg.cycle);
        break;
      case '/pkm/pose':
        this.latest.pose = msg;
        if (msg.e_c) {
          this.cEc.push(t, [0, 1, 2].map((i) => (msg.e_c[i] === null ? null : msg.e_c[i] * 1000)));
          if (this.cEa) this.cEa.push(t, [msg.e_c[3] === null ? null : msg.e_c[3] * RAD2DEG]);
        }
        break;
      case '/pkm/controller':
        this.latest.controller = msg;
        if (Array.isArray(msg.s)) {
          if (!this.cS) this.cS = this.chart('sliding variable s', 'rad/s', msg.s.map((_, i) => ({ label: `s${i + 1}`, color: JOINT_COLORS[i % JOINT_COLORS.length] })));
          this.cS.push(t, msg.s);
        }
        if (Array.isArray(msg.theta)) {
          if (!this.cTheta) this.cTheta = this.chart('estimates Θ̂', 'the law\u2019s units', msg.theta.map((_, i) => ({ label: `Θ̂${i + 1}`, color: JOINT_COLORS[i % JOINT_COLORS.length] })));
          this.cTheta.push(t, msg.theta);
        }
        break;
      case '/pkm/timing':
        this.latest.timing = msg;
        this.cTiming.push(t, [msg.compute_us, msg.lateness_us, msg.round_trip_us]);
        break;
      default:
        break;
    }
  }

  // ------------------------------------------------------------------ gains

  parameterValues(list) {
    for (const p of list) this.params.set(p.name, p.value);
    this.drawGains();
  }

  status(level, message) {
    report('liveStatus', message);
    this.statusLog.unshift({ level, message });
    this.statusLog.length = Math.min(this.statusLog.length, 6);
    this.statusEl.textContent = '';
    for (const s of this.statusLog) this.statusEl.append(el('div', { class: s.level >= 2 ? 'pkm-bad' : 'pkm-ok', text: s.message }));
  }

  gainVector(name) {
    const v = this.params.get(name);
    if (Array.isArray(v)) return v.slice();
    return Array.from({ length: this.n }, () => v);
  }

  send(parameters) {
    this.setId += 1;
    this.client.setParameters(parameters, `page-${this.setId}`);
  }

  drawGains() {
    const g = this.gainsEl;
    const gains = [...this.params.keys()].filter((k) => k.startsWith('/gains/'));
    // rebuild only when the set of gains changes; otherwise update the values in place
    const key = gains.join(',') + (this.tune ? ':tune' : '');
    if (this.gainsKey !== key) {
      this.gainsKey = key;
      g.textContent = '';
      this.sliders = new Map();
      if (gains.length === 0) g.append(el('div', { class: 'pkm-note', text: 'this law has no tunable gain' }));
      if (!this.tune) g.append(el('div', { class: 'pkm-note', text: 'read-only: start the run with --tune to change them here' }));
      // the tunable gains first (a slider per joint within the bounds), then the others
      // (read-only: one row with the value of every joint)
      const tunable = (name) => this.tune && this.bounds && this.bounds[name.slice('/gains/'.length)];
      for (const name of [...gains.filter(tunable), ...gains.filter((n) => !tunable(n))]) {
        const gain = name.slice('/gains/'.length);
        const b = tunable(name);
        const rows = [];
        if (!b) {
          const val = el('span', { class: 'pkm-val pkm-fixed' });
          g.append(el('div', { class: 'pkm-row' }, el('label', { text: gain }), val));
          rows.push({ input: null, val, all: true });
          this.sliders.set(name, rows);
          continue;
        }
        g.append(el('div', { class: 'pkm-gain-name', text: gain }));
        for (let j = 0; j < this.n; j++) {
          const val = el('span', { class: 'pkm-val' });
          const input = el('input', { type: 'range', 'data-gain': gain, 'data-joint': String(j) });
          input.min = String(b.min[j]);
          input.max = String(b.max[j]);
          input.step = 'any'; // no snapping: the slider shows the value in force
          input.addEventListener('input', () => (val.textContent = Number(input.value).toPrecision(4)));
          input.addEventListener('change', () => {
            const v = this.gainVector(name);
            v[j] = Number(input.value);
            this.send([{ name, value: v }]);
          });
          g.append(el('div', { class: 'pkm-row' }, el('label', { text: `joint ${j + 1}` }), input, val));
          rows.push({ input, val });
        }
        this.sliders.set(name, rows);
      }
      if (this.tune) {
        const revert = el('button', { type: 'button', text: 'revert' });
        revert.addEventListener('click', () => this.send([{ name: '/tuning/revert', value: true }]));
        const buttons = el('div', { class: 'pkm-row' }, revert);
        if (this.params.has('/tuning/save')) {
          const save = el('button', { type: 'button', text: 'save' });
          save.addEventListener('click', () => this.send([{ name: '/tuning/save', value: true }]));
          buttons.append(save);
        }
        g.append(buttons);
      }
    }
    for (const [name, rows] of this.sliders) {
      const v = this.gainVector(name);
      const show = (x) => (typeof x === 'number' ? x.toPrecision(4) : '—');
      rows.forEach((r, j) => {
        if (r.all) {
          r.val.textContent = v.every((x) => x === v[0]) ? `${show(v[0])} (every joint)` : v.map(show).join(', ');
          return;
        }
        r.val.textContent = show(v[j]);
        if (r.input && document.activeElement !== r.input) r.input.value = String(v[j]);
      });
    }
  }

  // ------------------------------------------------------------------ drawing

  loop() {
    const j = this.latest.joints;
    const p = this.latest.pose;
    if (j && p && Array.isArray(p.x) && p.x.every((v) => v !== null) && j.q.every((v) => v !== null)) {
      this.robot.setVisible(true);
      this.robot.setPose(p.x, j.q);
      // the tool point P, desired (white) and actual with its error magnified
      const xd = Array.isArray(p.x_d) && p.x_d.every((v) => v !== null) ? p.x_d : p.x;
      const m = MAGNIFY;
      this.desired.position.set(xd[0], xd[1], xd[2]);
      this.actual.position.set(xd[0] + m * (p.x[0] - xd[0]), xd[1] + m * (p.x[1] - xd[1]), xd[2] + m * (p.x[2] - xd[2]));
    }
    if (j) this.timeHud.textContent = `t = ${num(j.t, 3)} s · cycle ${j.cycle}`;
    const tm = this.latest.timing;
    if (tm) {
      const rows = [
        ['state', tm.state],
        ['compute', `${num(tm.compute_us, 1)} µs`],
        ['lateness', `${num(tm.lateness_us, 1)} µs`],
        ['round trip', tm.round_trip_us === null ? 'n/a' : `${num(tm.round_trip_us, 1)} µs`],
        ['deadline misses', tm.misses],
        ['missing measurements', tm.missing_measurements],
        ['skipped cycles', tm.skipped_cycles],
        ['frames dropped', tm.dropped_frames],
        ['messages here', this.messages],
      ];
      const key = rows.map((r) => r.join('=')).join(';');
      if (key !== this.loopKey) {
        this.loopKey = key;
        this.loopEl.textContent = '';
        for (const [k, v] of rows) this.loopEl.append(el('div', { class: 'pkm-row' }, el('label', { text: k }), el('span', { class: 'pkm-val', text: String(v) })));
      }
    }
    report('liveMessages', this.messages);
    for (const c of this.charts) c.draw(this.span);
    this.renderer.render(this.world, this.camera);
    requestAnimationFrame(() => this.loop());
  }
}

function start() {
  const root = document.getElementById('pkm-live');
  const style = document.createElement('style');
  style.textContent = css + liveCss;
  document.head.append(style);
  try {
    const header = JSON.parse(document.getElementById('pkm-live-header').textContent);
    document.title = `${header.title} — pkm live`;
    new LivePage(root, header);
  } catch (e) {
    console.error(e);
    fail(root, String((e && e.message) || e));
  }
}

start();
