//! The robot as a MuJoCo model: MJCF text of the plant (`pkm robot export ROBOT --format mjcf`).
//!
//! The model is the plant of [`Plant`](crate::Plant) with [`PlantConfig::ideal`](crate::PlantConfig::ideal)
//! (no payload, no mismatch; friction only if asked for), written as MuJoCo bodies, joints and
//! equality constraints:
//!
//! * **plate part A**: a body on three slide joints `x`, `y`, `z` (the plate translates only:
//!   that is what the forearm parallelograms do, and the plant models it that way, so the
//!   parallelograms are not rebuilt rod by rod);
//! * **plate part B** (screw plate): a body on a slide joint `lift` along z in part A, its
//!   height above part A. The screw makes the tool rotation a function of it,
//!   `α = (lift − h0)/k`, so the tool shaft is no body of its own: its kinetic energy
//!   `½ I_p α̇² = ½ (I_p/k²) lifṫ²` is the `armature` `I_p/k²` of the `lift` joint, exactly.
//!   (A tool hinge tied to `lift` by a `joint` equality constraint is the other way to write
//!   it; with MuJoCo's soft constraints it gave joint accelerations 10 % off pkm's at the
//!   working box's corner, against 1e-3 this way, and costs one constraint more.) `k` and `h0`
//!   are in the model as the custom numerics `screw_k` and `screw_h0`;
//! * **rear arm `i`**: a body on the actuated hinge `q{i}` at `A_i`, axis `e_z × e_i` (so that
//!   `q > 0` turns the arm down, as in pkm), `armature` = the rotor inertia, the arm's mass at
//!   `rear_arm_com` along it with the rest of `rear_arm_inertia` about its centre of mass;
//! * **forearm `i`**: a slender rod `B_i → C_i` of mass `forearm_mass`, inertia `m L²/12` across
//!   and `1e-8` of it along its axis, on a universal joint at the elbow (hinge `fa{i}_u` parallel
//!   to the actuator axis, then hinge `fa{i}_v` across the rod): the rod's direction is free and
//!   its spin about its own axis, which carries no energy in pkm's rod, is not a degree of
//!   freedom (a ball joint would leave that spin with a near-zero inertia and MuJoCo's mass
//!   matrix near singular);
//! * **closure** `closure{i}`: a `connect` equality constraint (a ball joint, 3 rows) between
//!   the rod's lower end and the plate part the leg drives (`C_i`);
//! * **actuators** `motor{i}`: `motor` on `q{i}`, gear 1 (the control is the joint torque in
//!   N·m), `ctrlrange` = ± the torque limit;
//! * gravity `(0, 0, −9.81)`, timestep and the implicit-fast integrator, contacts off (geoms are
//!   for viewing only).
//!
//! Every body is written at the robot's home pose (the inverse model's joint angles), with the
//! joints' `ref` set so that MuJoCo's joint values are pkm's: `q{i}` is `q_i`, `x`, `y`, `z`
//! are `P`, `lift` is the height of part B above part A (`h0 + k α`); the forearm hinges are
//! 0 at home. Frames are aligned with the base frame at home.
//!
//! **Constraint settings.** The equality constraints are soft in MuJoCo: `solref = "2e-4 1"` at
//! dt = 1e-4 (a time constant of twice the timestep, the smallest MuJoCo accepts, critically damped) and
//! `solimp = "0.9999 0.9999 0.001 0.5 2"` (the largest impedance it accepts, at every
//! violation). With impedance `d`, the constraint forces leave a fraction about `(1 − d)/d`
//! (1e-4) of the unconstrained acceleration along the constrained directions: MuJoCo's joint
//! accelerations differ from the exact closed-chain ones by that order, which is what
//! `docs/mujoco.md` measures.
//!
//! Numbers are written in Rust's shortest round-trip form, so MuJoCo reads the exact `f64`
//! values of the geometry.

use std::fmt::Write;

use nalgebra::{Matrix3, Vector3};

use crate::plant::Friction;
use crate::robot::{Robot, GRAVITY};
use crate::ModelError;

/// What the MJCF model needs beyond the robot description.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MjcfOptions {
    /// Actuator torque limit, the motors' `ctrlrange` (N·m).
    pub torque_limit: f64,
    /// MuJoCo's timestep (s).
    pub timestep: f64,
    /// Actuator friction: `f_v` becomes the hinges' `damping`, `f_c` their `frictionloss`
    /// (MuJoCo's dry friction, a constraint, not pkm's `tanh`); [`Friction::NONE`] writes neither.
    pub friction: Friction,
}

impl MjcfOptions {
    /// Torque limit `torque_limit`, timestep 1e-4 s, no friction.
    pub fn new(torque_limit: f64) -> Self {
        Self {
            torque_limit,
            timestep: 1e-4,
            friction: Friction::NONE,
        }
    }
}

/// `solref` of the equality constraints at timestep `dt`: a time constant of `2 dt` (the
/// smallest MuJoCo accepts), damping ratio 1.
pub fn solref(dt: f64) -> String {
    format!("{} 1", num(2.0 * dt))
}
/// `solimp` of the equality constraints (d0, d_width, width, midpoint, power).
pub const SOLIMP: &str = "0.9999 0.9999 0.001 0.5 2";
/// The smallest mass written for a moving body (kg): MuJoCo rejects a moving body without
/// mass, so a zero mass of the description becomes this.
pub const MASS_FLOOR: f64 = 1e-9;

/// A number in its shortest round-trip form (exponent notation for very small or large ones).
fn num(x: f64) -> String {
    let x = if x == 0.0 { 0.0 } else { x };
    if x == 0.0 || (1e-4..1e7).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

fn v3(v: &Vector3<f64>) -> String {
    format!("{} {} {}", num(v.x), num(v.y), num(v.z))
}

/// `fullinertia` attribute order: Ixx Iyy Izz Ixy Ixz Iyz.
fn full(i: &Matrix3<f64>) -> String {
    format!(
        "{} {} {} {} {} {}",
        num(i[(0, 0)]),
        num(i[(1, 1)]),
        num(i[(2, 2)]),
        num(i[(0, 1)]),
        num(i[(0, 2)]),
        num(i[(1, 2)])
    )
}

fn check(field: &str, v: f64, ok: bool, allowed: &str) -> Result<(), ModelError> {
    if ok {
        Ok(())
    } else {
        Err(ModelError::invalid(field, v, allowed))
    }
}

impl<const N: usize> Robot<N> {
    /// The robot as a MuJoCo MJCF model (see the [module](crate::mjcf) for what it holds).
    ///
    /// Errors: a torque limit or timestep that is not finite and > 0, a friction coefficient
    /// below 0, a rear arm whose inertia about its axis is smaller than its mass times the
    /// square of its centre-of-mass distance, less the rotor's (no rigid body has that), or a
    /// forearm along its actuator axis at the home pose (the universal joint's singularity).
    pub fn to_mjcf(&self, options: &MjcfOptions) -> Result<String, ModelError> {
        let o = options;
        check(
            "torque_limit",
            o.torque_limit,
            o.torque_limit.is_finite() && o.torque_limit > 0.0,
            "a finite torque > 0 (N·m)",
        )?;
        check(
            "timestep",
            o.timestep,
            o.timestep.is_finite() && o.timestep > 0.0 && o.timestep <= 0.1,
            "a finite step in (0, 0.1] (s)",
        )?;
        check(
            "friction.viscous",
            o.friction.viscous,
            o.friction.viscous.is_finite() && o.friction.viscous >= 0.0,
            "a finite value ≥ 0 (N·m·s/rad)",
        )?;
        check(
            "friction.coulomb",
            o.friction.coulomb,
            o.friction.coulomb.is_finite() && o.friction.coulomb >= 0.0,
            "a finite value ≥ 0 (N·m)",
        )?;
        let inr = &self.inertia;
        // the rear arm: inertia about its centre of mass (about the axis), the rest to the rotor
        let arm_com_inertia = inr.rear_arm_inertia - inr.rear_arm_mass * inr.rear_arm_com * inr.rear_arm_com;
        let inertia_floor = 1e-12;
        let (arm_inertia, armature) = if arm_com_inertia >= inertia_floor {
            (arm_com_inertia, inr.actuator_inertia)
        } else {
            (inertia_floor, inr.actuator_inertia + arm_com_inertia - inertia_floor)
        };
        check(
            "inertia.rear_arm_inertia",
            inr.rear_arm_inertia,
            armature >= 0.0,
            "at least rear_arm_mass · rear_arm_com² − actuator_inertia (kg·m²): the inertia of a rigid arm about its axis",
        )?;

        let home = self.home;
        let q_home = self.ik(&home).map_err(|e| ModelError::Assembly {
            message: format!("the home pose: {e}"),
        })?;
        let p = Vector3::new(home[0], home[1], home[2]);
        let alpha = Self::alpha(&home);
        let screw = N == 4;
        let lift = self.h0 + self.k * alpha;

        let mut x = String::new();
        let w = &mut x;
        self.mjcf_head(w, o, screw);
        self.mjcf_plate(w, &p, lift, screw);
        let closures = self.mjcf_legs(w, o, &q_home, &home, armature, arm_inertia, screw)?;
        mjcf_tail(w, o, &closures, screw, self.k, self.h0);
        Ok(x)
    }
}

impl<const N: usize> Robot<N> {
    /// The MJCF's comment, compiler, options, defaults and the base.
    fn mjcf_head(&self, w: &mut String, o: &MjcfOptions, screw: bool) {
        let _ = writeln!(
            w,
            "<!-- {}: the pkm plant as a MuJoCo model (pkm robot export). Joint values are pkm's: q1..q{N} the actuated joints (rad){}. -->",
            xml_escape(self.name()).replace("--", "- -"),
            if screw {
                ", x y z the position of plate part A (m), lift the height of part B above it (m): the tool angle is alpha = (lift - screw_h0) / screw_k"
            } else {
                ", x y z the plate's position (m)"
            }
        );
        let _ = writeln!(w, "<mujoco model=\"{}\">", xml_escape(self.name()));
        let _ = writeln!(
            w,
            "  <compiler angle=\"radian\" inertiafromgeom=\"false\" autolimits=\"true\"/>"
        );
        let _ = writeln!(
            w,
            "  <option timestep=\"{}\" integrator=\"implicitfast\" gravity=\"0 0 {}\">",
            num(o.timestep),
            num(-GRAVITY)
        );
        let _ = writeln!(w, "    <flag contact=\"disable\"/>");
        let _ = writeln!(w, "  </option>");
        let _ = writeln!(w, "  <default>");
        let _ = writeln!(w, "    <geom contype=\"0\" conaffinity=\"0\" group=\"1\"/>");
        let _ = writeln!(
            w,
            "    <equality solref=\"{}\" solimp=\"{SOLIMP}\"/>",
            solref(o.timestep)
        );
        let _ = writeln!(w, "  </default>");
        let _ = writeln!(w, "  <worldbody>");
        let _ = writeln!(w, "    <light pos=\"0 0 1.5\" dir=\"0 0 -1\"/>");
        let reach = self.legs.iter().map(|g| g.pivot.norm()).fold(0.0, f64::max);
        let _ = writeln!(
            w,
            "    <geom name=\"base\" type=\"cylinder\" size=\"{} 0.005\" pos=\"0 0 0.01\" rgba=\"0.5 0.5 0.5 0.4\"/>",
            num(reach + 0.05)
        );
    }

    /// The plate: part A on three slides at `p`, part B on the lift `lift` above it (4 DOF).
    fn mjcf_plate(&self, w: &mut String, p: &Vector3<f64>, lift: f64, screw: bool) {
        let inr = &self.inertia;
        // the plate
        let r_plate = self.legs.iter().map(|g| g.attach.norm()).fold(0.0, f64::max).max(1e-3);
        let disc = |m: f64| {
            let i = m * r_plate * r_plate / 4.0;
            format!("{} {} {}", num(i), num(i), num(2.0 * i))
        };
        let m_a = inr.plate_a_mass.max(MASS_FLOOR);
        let m_plate = m_a;
        let _ = writeln!(w, "    <body name=\"plate_a\" pos=\"{}\">", v3(p));
        for (c, name) in ["x", "y", "z"].iter().enumerate() {
            let mut axis = Vector3::zeros();
            axis[c] = 1.0;
            let _ = writeln!(
                w,
                "      <joint name=\"{name}\" type=\"slide\" axis=\"{}\" ref=\"{}\"/>",
                v3(&axis),
                num(p[c])
            );
        }
        let _ = writeln!(
            w,
            "      <inertial pos=\"0 0 0\" mass=\"{}\" diaginertia=\"{}\"/>",
            num(m_plate),
            disc(m_plate)
        );
        let _ = writeln!(
            w,
            "      <geom type=\"cylinder\" size=\"{} 0.005\" rgba=\"0.2 0.4 0.8 1\"/>",
            num(r_plate)
        );
        if screw {
            let m_b = inr.plate_b_mass.max(MASS_FLOOR);
            let _ = writeln!(w, "      <body name=\"plate_b\" pos=\"0 0 {}\">", num(lift));
            // the tool shaft turns with α = (lift − h0)/k: its ½ I_p α̇² is ½ (I_p/k²) lifṫ²
            let _ = writeln!(
                w,
                "        <joint name=\"lift\" type=\"slide\" axis=\"0 0 1\" ref=\"{}\" armature=\"{}\"/>",
                num(lift),
                num(inr.tool_inertia / (self.k * self.k))
            );
            let _ = writeln!(
                w,
                "        <inertial pos=\"0 0 0\" mass=\"{}\" diaginertia=\"{}\"/>",
                num(m_b),
                disc(m_b)
            );
            let _ = writeln!(
                w,
                "        <geom type=\"cylinder\" size=\"{} 0.005\" rgba=\"0.3 0.7 0.4 1\"/>",
                num(r_plate)
            );
            let _ = writeln!(w, "      </body>");
        }
        let _ = writeln!(w, "    </body>");
    }

    /// The legs: each rear arm on its actuated hinge (the rotor as armature), its forearm on a
    /// universal joint at the elbow; returns the closures of the forearms to the plate.
    #[allow(clippy::too_many_arguments)]
    fn mjcf_legs(
        &self,
        w: &mut String,
        o: &MjcfOptions,
        q_home: &crate::Vector<N>,
        home: &crate::Vector<N>,
        armature: f64,
        arm_inertia: f64,
        screw: bool,
    ) -> Result<Vec<String>, ModelError> {
        let inr = &self.inertia;
        let ez = Vector3::z();
        // the legs
        let m_ra = inr.rear_arm_mass.max(MASS_FLOOR);
        let m_fa = inr.forearm_mass.max(MASS_FLOOR);
        let damping = if o.friction.viscous > 0.0 {
            format!(" damping=\"{}\"", num(o.friction.viscous))
        } else {
            String::new()
        };
        let frictionloss = if o.friction.coulomb > 0.0 {
            format!(" frictionloss=\"{}\"", num(o.friction.coulomb))
        } else {
            String::new()
        };
        let mut closures = Vec::with_capacity(N);
        for (i, leg) in self.legs.iter().enumerate() {
            let n = i + 1;
            let axis = ez.cross(&leg.dir);
            let (c, s) = (q_home[i].cos(), q_home[i].sin());
            let u = leg.dir * c - ez * s;
            let elbow = leg.pivot + u * self.l;
            let plate_point = self.plate_point(i, home);
            let rod = plate_point - elbow;
            let len = rod.norm();
            let r = rod / len;
            let across = axis.cross(&r);
            if across.norm() < 1e-6 {
                return Err(ModelError::Assembly {
                    message: format!(
                        "the forearm of leg {n} lies along its actuator axis at the home pose: the export's universal joint is singular there"
                    ),
                });
            }
            let across = across.normalize();
            let _ = writeln!(w, "    <body name=\"arm{n}\" pos=\"{}\">", v3(&leg.pivot));
            let _ = writeln!(
                w,
                "      <joint name=\"q{n}\" type=\"hinge\" axis=\"{}\" ref=\"{}\" armature=\"{}\"{damping}{frictionloss}/>",
                v3(&axis),
                num(q_home[i]),
                num(armature)
            );
            let _ = writeln!(
                w,
                "      <inertial pos=\"{}\" mass=\"{}\" diaginertia=\"{} {} {}\"/>",
                v3(&(u * inr.rear_arm_com)),
                num(m_ra),
                num(arm_inertia),
                num(arm_inertia),
                num(arm_inertia)
            );
            let _ = writeln!(
                w,
                "      <geom type=\"capsule\" fromto=\"0 0 0 {}\" size=\"0.012\" rgba=\"0.7 0.7 0.7 1\"/>",
                v3(&(u * self.l))
            );
            let _ = writeln!(w, "      <body name=\"forearm{n}\" pos=\"{}\">", v3(&(u * self.l)));
            let _ = writeln!(
                w,
                "        <joint name=\"fa{n}_u\" type=\"hinge\" axis=\"{}\"/>",
                v3(&axis)
            );
            let _ = writeln!(
                w,
                "        <joint name=\"fa{n}_v\" type=\"hinge\" axis=\"{}\"/>",
                v3(&across)
            );
            let across_inertia = m_fa * len * len / 12.0;
            let rr = r * r.transpose();
            let tensor = (Matrix3::identity() - rr) * across_inertia + rr * (1e-8 * across_inertia);
            let _ = writeln!(
                w,
                "        <inertial pos=\"{}\" mass=\"{}\" fullinertia=\"{}\"/>",
                v3(&(rod / 2.0)),
                num(m_fa),
                full(&tensor)
            );
            let _ = writeln!(
                w,
                "        <geom type=\"capsule\" fromto=\"0 0 0 {}\" size=\"0.006\" rgba=\"0.8 0.8 0.8 1\"/>",
                v3(&rod)
            );
            let _ = writeln!(w, "      </body>");
            let _ = writeln!(w, "    </body>");
            let part = if screw && leg.sigma != 0.0 {
                "plate_b"
            } else {
                "plate_a"
            };
            closures.push(format!(
                "    <connect name=\"closure{n}\" body1=\"forearm{n}\" body2=\"{part}\" anchor=\"{}\"/>",
                v3(&rod)
            ));
        }
        Ok(closures)
    }
}

/// The closures, the motors and the screw's constants, and the end of the document.
fn mjcf_tail(w: &mut String, o: &MjcfOptions, closures: &[String], screw: bool, k: f64, h0: f64) {
    let _ = writeln!(w, "  </worldbody>");
    let _ = writeln!(w, "  <equality>");
    for c in closures {
        let _ = writeln!(w, "{c}");
    }
    let _ = writeln!(w, "  </equality>");
    let _ = writeln!(w, "  <actuator>");
    for n in 1..=closures.len() {
        let _ = writeln!(
            w,
            "    <motor name=\"motor{n}\" joint=\"q{n}\" gear=\"1\" ctrlrange=\"{} {}\"/>",
            num(-o.torque_limit),
            num(o.torque_limit)
        );
    }
    let _ = writeln!(w, "  </actuator>");
    if screw {
        // the screw's constants, for α = (lift − h0)/k
        let _ = writeln!(w, "  <custom>");
        let _ = writeln!(w, "    <numeric name=\"screw_k\" data=\"{}\"/>", num(k));
        let _ = writeln!(w, "    <numeric name=\"screw_h0\" data=\"{}\"/>", num(h0));
        let _ = writeln!(w, "  </custom>");
    }
    let _ = writeln!(w, "</mujoco>");
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RobotDescription;

    /// The elements of an XML text (comments skipped): name, attributes, and whether the tags
    /// nest properly (every closing tag closes the innermost open one).
    fn elements(xml: &str) -> Vec<(String, Vec<(String, String)>)> {
        let mut out = Vec::new();
        let mut open: Vec<String> = Vec::new();
        let mut rest = xml;
        while let Some(start) = rest.find('<') {
            rest = &rest[start..];
            if rest.starts_with("<!--") {
                let end = rest.find("-->").expect("a closed comment");
                rest = &rest[end + 3..];
                continue;
            }
            let end = rest.find('>').expect("a closed tag");
            let tag = &rest[1..end];
            rest = &rest[end + 1..];
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(open.pop().as_deref(), Some(name), "</{name}> closes another element");
                continue;
            }
            let self_closing = tag.ends_with('/');
            let tag = tag.trim_end_matches('/');
            let name = tag.split_whitespace().next().unwrap().to_string();
            let mut attrs = Vec::new();
            let mut a = &tag[name.len()..];
            while let Some(eq) = a.find("=\"") {
                let key = a[..eq].trim().to_string();
                let close = a[eq + 2..].find('"').unwrap();
                attrs.push((key, a[eq + 2..eq + 2 + close].to_string()));
                a = &a[eq + 2 + close + 1..];
            }
            if !self_closing {
                open.push(name.clone());
            }
            out.push((name, attrs));
        }
        assert!(open.is_empty(), "unclosed elements {open:?}");
        out
    }

    fn attr<'a>(e: &'a (String, Vec<(String, String)>), key: &str) -> Option<&'a str> {
        e.1.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }

    fn nums(s: &str) -> Vec<f64> {
        s.split_whitespace().map(|t| t.parse().unwrap()).collect()
    }

    fn count(els: &[(String, Vec<(String, String)>)], name: &str, ty: Option<&str>) -> usize {
        els.iter()
            .filter(|e| e.0 == name && ty.is_none_or(|t| attr(e, "type") == Some(t)))
            .count()
    }

    fn structure<const N: usize>(robot: &Robot<N>) {
        let xml = robot.to_mjcf(&MjcfOptions::new(127.0)).unwrap();
        let els = elements(&xml);
        let screw = N == 4;
        // plate A and part B (screw plate), one arm and one forearm per leg
        assert_eq!(count(&els, "body", None), 1 + usize::from(screw) + 2 * N);
        // actuated hinges and two per universal joint
        assert_eq!(count(&els, "joint", Some("hinge")), 3 * N);
        assert_eq!(count(&els, "joint", Some("slide")), 3 + usize::from(screw));
        // one ball-joint closure per leg, nothing else
        let connects: Vec<_> = els.iter().filter(|e| e.0 == "connect").collect();
        assert_eq!(connects.len(), N);
        let equality = els.iter().rposition(|e| e.0 == "equality").unwrap();
        let actuator = els.iter().position(|e| e.0 == "actuator").unwrap();
        assert_eq!(
            actuator - equality - 1,
            N,
            "the equality section holds the closures only"
        );
        if screw {
            // the tool shaft's inertia on the lift, and the screw's constants
            let lift = els.iter().find(|e| attr(e, "name") == Some("lift")).unwrap();
            let armature = nums(attr(lift, "armature").unwrap())[0];
            let k = robot.k;
            assert!((armature - robot.inertia.tool_inertia / (k * k)).abs() < 1e-15 * armature);
            let numeric = |n: &str| {
                let e = els
                    .iter()
                    .find(|e| e.0 == "numeric" && attr(e, "name") == Some(n))
                    .unwrap();
                nums(attr(e, "data").unwrap())[0]
            };
            assert_eq!(numeric("screw_k"), k);
            assert_eq!(numeric("screw_h0"), robot.h0);
        }
        let q_home = robot.ik(&robot.home).unwrap();
        for (i, leg) in robot.legs.iter().enumerate() {
            let n = i + 1;
            let c = connects[i];
            assert_eq!(attr(c, "body1"), Some(format!("forearm{n}").as_str()));
            let part = if screw && leg.sigma != 0.0 {
                "plate_b"
            } else {
                "plate_a"
            };
            assert_eq!(attr(c, "body2"), Some(part), "leg {n}");
            // the anchor is the rod B_i → C_i: its length is the forearm's
            let rod = nums(attr(c, "anchor").unwrap());
            let len = (rod[0] * rod[0] + rod[1] * rod[1] + rod[2] * rod[2]).sqrt();
            assert!((len - robot.big_l).abs() < 1e-12, "leg {n}: {len} vs {}", robot.big_l);
            // the actuated hinge: pkm's joint value at home, the rotor as armature
            let hinge = els
                .iter()
                .find(|e| e.0 == "joint" && attr(e, "name") == Some(format!("q{n}").as_str()))
                .unwrap();
            assert_eq!(
                nums(attr(hinge, "ref").unwrap())[0],
                q_home[i],
                "leg {n}: exact round trip"
            );
            assert_eq!(
                nums(attr(hinge, "armature").unwrap())[0],
                robot.inertia.actuator_inertia
            );
            // q > 0 turns the arm down: axis × e_i = −e_z
            let axis = nums(attr(hinge, "axis").unwrap());
            let down = Vector3::new(axis[0], axis[1], axis[2]).cross(&leg.dir);
            assert!((down + Vector3::z()).norm() < 1e-15);
            let motor = els
                .iter()
                .find(|e| e.0 == "motor" && attr(e, "joint") == Some(format!("q{n}").as_str()))
                .unwrap();
            assert_eq!(attr(motor, "gear"), Some("1"));
            assert_eq!(nums(attr(motor, "ctrlrange").unwrap()), vec![-127.0, 127.0]);
        }
        assert_eq!(count(&els, "motor", None), N);
        // every moving body has a mass; their sum is the robot's
        let mass: f64 = els
            .iter()
            .filter(|e| e.0 == "inertial")
            .map(|e| nums(attr(e, "mass").unwrap())[0])
            .sum();
        let i = &robot.inertia;
        let total = robot.moving_mass() + N as f64 * i.rear_arm_mass;
        assert!((mass - total).abs() < 1e-12 * total, "{mass} vs {total}");
        let option = els.iter().find(|e| e.0 == "option").unwrap();
        assert_eq!(attr(option, "integrator"), Some("implicitfast"));
        assert_eq!(attr(option, "gravity"), Some("0 0 -9.81"));
    }

    #[test]
    fn the_models_have_one_closure_per_leg() {
        structure(&Robot::<4>::new(RobotDescription::veloce()).unwrap());
        structure(&Robot::<3>::new(RobotDescription::delta()).unwrap());
    }

    #[test]
    fn friction_becomes_damping_and_frictionloss() {
        let r = Robot::<4>::new(RobotDescription::veloce()).unwrap();
        let plain = r.to_mjcf(&MjcfOptions::new(127.0)).unwrap();
        assert!(!plain.contains("damping=") && !plain.contains("frictionloss="));
        let o = MjcfOptions {
            friction: Friction::default(),
            ..MjcfOptions::new(127.0)
        };
        let els = elements(&r.to_mjcf(&o).unwrap());
        let hinges: Vec<_> = els
            .iter()
            .filter(|e| e.0 == "joint" && attr(e, "name").is_some_and(|n| n.starts_with('q')))
            .collect();
        assert_eq!(hinges.len(), 4);
        for h in hinges {
            assert_eq!(attr(h, "damping"), Some("0.05"));
            assert_eq!(attr(h, "frictionloss"), Some("0.1"));
        }
    }

    #[test]
    fn bad_options_and_impossible_arms_are_named() {
        let r = Robot::<4>::new(RobotDescription::veloce()).unwrap();
        for (o, field) in [
            (MjcfOptions::new(0.0), "torque_limit"),
            (MjcfOptions::new(f64::NAN), "torque_limit"),
            (
                MjcfOptions {
                    timestep: -1e-4,
                    ..MjcfOptions::new(127.0)
                },
                "timestep",
            ),
        ] {
            let e = r.to_mjcf(&o).unwrap_err().to_string();
            assert!(e.contains(&format!("`{field}`")), "{e}");
        }
        // an arm lighter about its axis than its own mass at its centre of mass allows
        let mut d = RobotDescription::veloce();
        d.inertia.rear_arm_inertia = 0.0;
        d.inertia.actuator_inertia = 1e-4;
        let r = Robot::<4>::new(d).unwrap();
        let e = r.to_mjcf(&MjcfOptions::new(127.0)).unwrap_err().to_string();
        assert!(e.contains("inertia.rear_arm_inertia"), "{e}");
        // ... unless the rotor makes up for it: the difference goes to the armature
        let mut d = RobotDescription::veloce();
        d.inertia.rear_arm_inertia = 0.0;
        d.inertia.actuator_inertia = 0.01;
        let r = Robot::<4>::new(d).unwrap();
        let els = elements(&r.to_mjcf(&MjcfOptions::new(127.0)).unwrap());
        let q1 = els.iter().find(|e| attr(e, "name") == Some("q1")).unwrap();
        let armature = nums(attr(q1, "armature").unwrap())[0];
        assert!((armature - (0.01 - 0.541 * 0.01 - 1e-12)).abs() < 1e-15, "{armature}");
    }
}
