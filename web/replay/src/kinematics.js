// The few kinematic formulas the drawing needs (docs/model.md §1-§2, the same conventions as
// pkm-model): elbow B_i(q_i) = A_i + l (cos q_i e_i − sin q_i e_z); plate point
// C_i(X) = P + c_i + σ_i (h0 + k α) e_z; and the closed-form inverse model (elbow-out branch)
// for the magnified ghost poses. Positions are {x, y, z} objects (three.js Vector3).

/** α of a pose (0 for a 3-DOF robot). */
export function alphaOf(scene, x) {
  return scene.dof === 4 ? x[3] : 0;
}

/** Height of plate part B above part A at pose `x` (0 for a rigid plate). */
export function liftOf(scene, x) {
  return scene.plate.kind === 'screw' ? scene.plate.h0 + scene.plate.k * alphaOf(scene, x) : 0;
}

/** Elbow B_i for joint angle `q`. */
export function elbow(scene, leg, q, out) {
  const c = Math.cos(q);
  const s = Math.sin(q);
  const l = scene.rear_arm;
  return out.set(leg.pivot[0] + l * c * leg.dir[0], leg.pivot[1] + l * c * leg.dir[1], leg.pivot[2] - l * s);
}

/** Forearm lower end C_i at pose `x`. */
export function platePoint(scene, leg, x, out) {
  const lift = leg.part === 'B' ? liftOf(scene, x) : 0;
  return out.set(x[0] + leg.attach[0], x[1] + leg.attach[1], x[2] + leg.attach[2] + lift);
}

/**
 * Inverse geometric model: writes q into `qOut` and returns true, or returns false when a leg
 * cannot reach `x`.
 */
export function inverse(scene, x, qOut) {
  const l = scene.rear_arm;
  const L = scene.forearm;
  for (let i = 0; i < scene.legs.length; i++) {
    const leg = scene.legs[i];
    const lift = leg.part === 'B' ? liftOf(scene, x) : 0;
    const dx = x[0] + leg.attach[0] - leg.pivot[0];
    const dy = x[1] + leg.attach[1] - leg.pivot[1];
    const dz = x[2] + leg.attach[2] + lift - leg.pivot[2];
    const a = dx * leg.dir[0] + dy * leg.dir[1];
    const b = -dz;
    const K = (l * l + dx * dx + dy * dy + dz * dz - L * L) / (2 * l);
    const r = Math.hypot(a, b);
    if (!(Math.abs(K) <= r) || r === 0) return false;
    qOut[i] = Math.atan2(b, a) - Math.acos(K / r);
  }
  return true;
}
