// One drawn robot, built from the scene description that replay.rs derives from the robot
// description: base and actuators at the pivots, rear arms, forearm parallelograms as pairs of
// rods, the plate parts (two for the screw plate), the tool shaft with its screw and a flange
// that turns with α.

import * as THREE from 'three';
import { alphaOf, elbow, liftOf, platePoint } from './kinematics.js';

const Y = new THREE.Vector3(0, 1, 0);
const _a = new THREE.Vector3();
const _b = new THREE.Vector3();
const _d = new THREE.Vector3();

/** Places a unit-height, Y-aligned mesh (cylinder or box) between points a and b. */
export function span(mesh, a, b) {
  _d.subVectors(b, a);
  const len = _d.length();
  mesh.position.addVectors(a, b).multiplyScalar(0.5);
  if (len > 1e-12) mesh.quaternion.setFromUnitVectors(Y, _d.divideScalar(len));
  mesh.scale.set(1, Math.max(len, 1e-9), 1);
}

const vec = (v) => new THREE.Vector3(v[0], v[1], v[2]);

/** Materials of an opaque robot, or one translucent material of a ghost. */
function materials(ghostColor, opacity) {
  if (ghostColor !== null) {
    const m = new THREE.MeshStandardMaterial({
      color: ghostColor,
      transparent: true,
      opacity,
      depthWrite: false,
      roughness: 0.6,
      metalness: 0.0,
    });
    return { base: m, motor: m, arm: m, rod: m, joint: m, partA: m, partB: m, tool: m, flange: m };
  }
  const std = (color, metalness = 0.3, roughness = 0.5) =>
    new THREE.MeshStandardMaterial({ color, metalness, roughness });
  const base = std(0x55657a, 0.1, 0.85);
  base.transparent = true;
  base.opacity = 0.6;
  base.depthWrite = false;
  return {
    base,
    motor: std(0x2b2f36, 0.5, 0.4),
    arm: std(0xa9b3c1, 0.25, 0.5),
    rod: std(0xe6e1d3, 0.2, 0.4),
    joint: std(0x8a8f98, 0.6, 0.3),
    partA: std(0x7f93b0, 0.4, 0.4),
    partB: std(0xb8a27a, 0.5, 0.35),
    tool: std(0xb7bcc4, 0.7, 0.25),
    flange: std(0xe04b4b, 0.2, 0.5),
  };
}

export class RobotView {
  /**
   * @param scene the scene description (header.scene)
   * @param ghostColor null for an opaque robot, else the colour of a translucent ghost
   */
  constructor(scene, ghostColor = null, opacity = 0.3) {
    this.scene = scene;
    this.group = new THREE.Group();
    const d = scene.display;
    const m = (this.materials = materials(ghostColor, opacity));
    this.ghost = ghostColor !== null;
    const cyl = new THREE.CylinderGeometry(1, 1, 1, 20);
    const box = new THREE.BoxGeometry(1, 1, 1);
    const ball = new THREE.SphereGeometry(1, 16, 12);
    const add = (geom, mat, parent = this.group) => {
      const mesh = new THREE.Mesh(geom, mat);
      parent.add(mesh);
      return mesh;
    };

    // Base plate above the actuators, one bracket and one actuator per leg (not for a ghost:
    // the fixed parts of every ghost coincide with the reference robot's).
    if (!this.ghost) {
      const base = add(new THREE.CylinderGeometry(d.base_radius, d.base_radius, d.plate_thickness, 64), m.base);
      base.rotation.x = Math.PI / 2;
      base.position.set(0, 0, d.base_z + d.plate_thickness / 2);
    }
    this.legs = scene.legs.map((leg) => {
      const A = vec(leg.pivot);
      const u = vec(leg.axis);
      if (!this.ghost) this.fixedParts(leg, A, u, add, cyl, box);
      const arm = add(box, m.arm);
      const elbowBar = add(cyl, m.joint);
      const plateBar = add(cyl, m.joint);
      const rods = [add(cyl, m.rod), add(cyl, m.rod)];
      const ends = [0, 1, 2, 3].map(() => add(ball, m.joint));
      for (const e of ends) e.scale.setScalar(d.rod_radius * 1.7);
      return { leg, A, u, arm, elbowBar, plateBar, rods, ends, B: new THREE.Vector3(), C: new THREE.Vector3() };
    });

    // Plate parts: a hub on the screw axis and one spoke per leg to its attachment point.
    this.partA = new THREE.Group();
    this.partB = new THREE.Group();
    this.group.add(this.partA, this.partB);
    const screw = scene.plate.kind === 'screw';
    for (const [part, group, mat] of [
      ['A', this.partA, m.partA],
      ['B', this.partB, m.partB],
    ]) {
      const legs = scene.legs.filter((l) => l.part === part);
      if (legs.length === 0) continue;
      const hub = add(new THREE.CylinderGeometry(d.hub_radius, d.hub_radius, d.plate_thickness, 32), mat, group);
      hub.rotation.x = Math.PI / 2;
      for (const leg of legs) {
        const spoke = add(box, mat, group);
        _a.set(0, 0, 0);
        _b.set(leg.attach[0], leg.attach[1], leg.attach[2]);
        span(spoke, _a, _b);
        spoke.scale.x = spoke.scale.z = d.plate_thickness;
      }
      if (screw && part === 'B') {
        // the nut: a ring around the screw
        const nut = add(new THREE.CylinderGeometry(d.hub_radius * 0.75, d.hub_radius * 0.75, d.plate_thickness * 2.2, 24), mat, group);
        nut.rotation.x = Math.PI / 2;
      }
    }

    // Tool: shaft below part A (and the screw up through part B), turning with α.
    this.tool = new THREE.Group();
    this.group.add(this.tool);
    const shaftR = d.hub_radius * 0.3;
    const top = screw ? scene.plate.h0 + Math.abs(scene.plate.k) * Math.PI * 0.6 + 2 * d.plate_thickness : d.plate_thickness;
    const shaft = add(cyl, m.tool, this.tool);
    span(shaft, _a.set(0, 0, -d.tool_length), _b.set(0, 0, top));
    shaft.scale.x = shaft.scale.z = shaftR;
    const flange = add(box, m.flange, this.tool);
    span(flange, _a.set(-d.hub_radius * 0.4, 0, -d.tool_length), _b.set(d.hub_radius * 1.4, 0, -d.tool_length));
    flange.scale.x = flange.scale.z = shaftR * 1.2;
    if (screw) {
      // the screw's thread, with the screw's own lead: B rises by lead per turn of the tool
      const lead = 2 * Math.PI * scene.plate.k;
      const z0 = d.plate_thickness / 2;
      const turns = Math.max(1, Math.min(40, (top - z0) / Math.abs(lead)));
      const pts = [];
      for (let i = 0; i <= turns * 48; i++) {
        const a = (i / 48) * 2 * Math.PI;
        pts.push(new THREE.Vector3(shaftR * 1.35 * Math.cos(a), shaftR * 1.35 * Math.sin(a), z0 + (a / (2 * Math.PI)) * Math.abs(lead)));
      }
      const thread = new THREE.Line(
        new THREE.BufferGeometry().setFromPoints(pts),
        new THREE.LineBasicMaterial({ color: this.ghost ? ghostColor : 0x30343a, transparent: this.ghost, opacity: this.ghost ? opacity : 1 }),
      );
      this.tool.add(thread);
    }
  }

  /** An actuator at pivot A along axis u, and its bracket up to the base plate. */
  fixedParts(leg, A, u, add, cyl, box) {
    const d = this.scene.display;
    const m = this.materials;
    const motor = add(cyl, m.motor);
    _a.copy(A).addScaledVector(u, -d.motor_length / 2);
    _b.copy(A).addScaledVector(u, d.motor_length / 2);
    span(motor, _a, _b);
    motor.scale.x = motor.scale.z = d.motor_radius;
    // the actuator axis, through the motor
    const axis = new THREE.Line(
      new THREE.BufferGeometry().setFromPoints([
        A.clone().addScaledVector(u, -0.9 * d.motor_length),
        A.clone().addScaledVector(u, 0.9 * d.motor_length),
      ]),
      new THREE.LineDashedMaterial({ color: 0xe0c05a, dashSize: d.motor_length / 12, gapSize: d.motor_length / 18 }),
    );
    axis.computeLineDistances();
    this.group.add(axis);
    if (d.base_z > A.z + d.motor_radius * 0.5) {
      const bracket = add(box, m.base);
      _a.set(A.x, A.y, A.z);
      _b.set(A.x, A.y, d.base_z);
      span(bracket, _a, _b);
      bracket.scale.x = bracket.scale.z = d.motor_radius * 0.9;
    }
  }

  /** Sets the configuration: pose `x` (dof values) and joints `q` (dof values). */
  setPose(x, q) {
    const s = this.scene;
    const d = s.display;
    const w = d.rod_spacing / 2;
    for (let i = 0; i < this.legs.length; i++) {
      const g = this.legs[i];
      elbow(s, g.leg, q[i], g.B);
      platePoint(s, g.leg, x, g.C);
      span(g.arm, g.A, g.B);
      g.arm.scale.x = d.arm_width;
      g.arm.scale.z = d.arm_width * 0.6;
      _a.copy(g.B).addScaledVector(g.u, -w * 1.25);
      _b.copy(g.B).addScaledVector(g.u, w * 1.25);
      span(g.elbowBar, _a, _b);
      g.elbowBar.scale.x = g.elbowBar.scale.z = d.rod_radius * 1.3;
      _a.copy(g.C).addScaledVector(g.u, -w * 1.25);
      _b.copy(g.C).addScaledVector(g.u, w * 1.25);
      span(g.plateBar, _a, _b);
      g.plateBar.scale.x = g.plateBar.scale.z = d.rod_radius * 1.3;
      for (let j = 0; j < 2; j++) {
        const sgn = j === 0 ? -1 : 1;
        _a.copy(g.B).addScaledVector(g.u, sgn * w);
        _b.copy(g.C).addScaledVector(g.u, sgn * w);
        span(g.rods[j], _a, _b);
        g.rods[j].scale.x = g.rods[j].scale.z = d.rod_radius;
        g.ends[2 * j].position.copy(_a);
        g.ends[2 * j + 1].position.copy(_b);
      }
    }
    this.partA.position.set(x[0], x[1], x[2]);
    this.partB.position.set(x[0], x[1], x[2] + liftOf(s, x));
    this.tool.position.set(x[0], x[1], x[2]);
    this.tool.rotation.z = alphaOf(s, x);
  }

  setVisible(v) {
    this.group.visible = v;
  }
}
