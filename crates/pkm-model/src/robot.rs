//! Robot descriptions: the data that defines a Delta-like PKM.
//!
//! A [`RobotDescription`] is plain data (serde; the robot TOML files are read and written at the
//! edge, by `pkm_sim::robot_file`: the model layer reads no files); [`Robot::new`] validates it
//! and precomputes what the kinematics and dynamics need. A [`Robot`] is immutable: every
//! evaluation takes it by shared reference, so one description can serve many threads.
//!
//! Conventions (see `docs/model.md`): base frame at the centre of the actuator-axis plane, z up;
//! leg `i` has its actuator pivot `A_i`, the unit horizontal direction `e_i` of its rear arm at
//! `q_i = 0`, and turns downward for `q_i > 0`:
//! `B_i = A_i + l (cos q_i e_i − sin q_i e_z)`. The forearm's lower end is
//! `C_i = P + c_i + σ_i (h0 + k α) e_z`, with `c_i` the attachment offset on the plate and
//! `σ_i ∈ {0, 1}` the plate part the leg drives (only for the screw-coupled 4-leg plate).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::ModelError;
use crate::leg::LegLanes;
use crate::{Theta, Vector};

/// Gravity constant used everywhere (m/s², along −z).
pub const GRAVITY: f64 = 9.81;

/// Which plate part a leg drives (the `σ_i` of docs/model.md §1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PlatePart {
    /// Part A: carries the tool shaft and the screw; `σ_i = 0`.
    A,
    /// Part B: carries the nut, rides `h0 + k α` above part A; `σ_i = 1`.
    B,
}

/// One leg of the description.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegDescription {
    /// Actuator pivot `A_i` in the base frame (m).
    pub pivot: [f64; 3],
    /// Azimuth of the rear arm at `q_i = 0` (deg): `e_i = (cos, sin, 0)`; the actuator axis is
    /// horizontal and perpendicular to `e_i`.
    pub azimuth_deg: f64,
    /// Attachment offset `c_i` of the forearm's lower end on the plate, from `P` (m).
    pub attach: [f64; 3],
    /// Plate part driven by this leg (screw plate only; must be `A` for a rigid plate).
    #[serde(default = "default_part")]
    pub part: PlatePart,
}

fn default_part() -> PlatePart {
    PlatePart::A
}

/// The travelling plate's articulation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PlateDescription {
    /// One rigid translating plate (Delta): `X = (x, y, z)`.
    Rigid,
    /// Two-part plate coupled by a screw (Veloce): `X = (x, y, z, α)`.
    Screw {
        /// Screw lead (m per revolution); `k = lead / 2π`.
        lead: f64,
        /// Height of part B above part A at `α = 0` (m).
        h0: f64,
    },
}

/// Inertial parameters of the physical robot (docs/model.md §3-§4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InertiaDescription {
    /// Rotor inertia of one actuator about its axis (kg·m²).
    pub actuator_inertia: f64,
    /// Mass of one rear arm (kg).
    pub rear_arm_mass: f64,
    /// Distance of the rear arm's centre of mass from the actuator axis (m).
    pub rear_arm_com: f64,
    /// Inertia of one rear arm about the actuator axis, rotor excluded (kg·m²).
    pub rear_arm_inertia: f64,
    /// Mass of one forearm (kg), modelled as a slender rod.
    pub forearm_mass: f64,
    /// Mass of plate part A (the whole plate for a rigid plate) (kg).
    pub plate_a_mass: f64,
    /// Mass of plate part B (kg); zero for a rigid plate.
    #[serde(default)]
    pub plate_b_mass: f64,
    /// Inertia of the tool shaft about z (kg·m²); ignored for a rigid plate.
    #[serde(default)]
    pub tool_inertia: f64,
}

/// A Delta-like PKM as data. Built-ins: [`RobotDescription::veloce`], [`RobotDescription::delta`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    /// Name used in reports.
    pub name: String,
    /// Rear-arm length `l` (m).
    pub rear_arm: f64,
    /// Forearm length `L` (m).
    pub forearm: f64,
    /// The plate's articulation.
    pub plate: PlateDescription,
    /// Home pose `X` (m, rad), used for cold starts of the forward model.
    pub home: Vec<f64>,
    /// Lower corner of the working box (m, rad).
    pub workspace_min: Vec<f64>,
    /// Upper corner of the working box (m, rad).
    pub workspace_max: Vec<f64>,
    /// The inertial parameters.
    pub inertia: InertiaDescription,
    /// The legs, in order (3 or 4).
    #[serde(rename = "leg")]
    pub legs: Vec<LegDescription>,
}

impl RobotDescription {
    /// Veloce as in docs/model.md §1 and §5 (docs/paper.md): Table I values plus the
    /// reconstructed geometry (R_b = 0.16 m, r_p = 0.06 m, lead 0.1 m/rev, h0 = 0.04 m,
    /// σ = (0, 1, 0, 1)), plate split 0.600/0.399 kg and tool inertia 2e-4 kg·m².
    pub fn veloce() -> Self {
        let rb = 0.16;
        let rp = 0.06;
        let legs = (0..4)
            .map(|i| {
                let b = i as f64 * std::f64::consts::FRAC_PI_2;
                LegDescription {
                    pivot: [rb * b.cos(), rb * b.sin(), 0.0],
                    azimuth_deg: 90.0 * i as f64,
                    attach: [rp * b.cos(), rp * b.sin(), 0.0],
                    part: if i % 2 == 0 { PlatePart::A } else { PlatePart::B },
                }
            })
            .collect();
        let l: f64 = 0.2;
        let m_ra = 0.541;
        Self {
            name: "veloce".into(),
            rear_arm: l,
            forearm: 0.53,
            plate: PlateDescription::Screw { lead: 0.10, h0: 0.04 },
            home: vec![0.0, 0.0, -0.55, 0.0],
            workspace_min: vec![-0.1525, -0.1525, -0.6, -std::f64::consts::FRAC_PI_2],
            workspace_max: vec![0.1525, 0.1525, -0.5, std::f64::consts::FRAC_PI_2],
            inertia: InertiaDescription {
                actuator_inertia: 0.0041,
                rear_arm_mass: m_ra,
                rear_arm_com: l / 2.0,
                rear_arm_inertia: m_ra * l * l / 3.0,
                forearm_mass: 0.08,
                plate_a_mass: 0.600,
                plate_b_mass: 0.399,
                tool_inertia: 2.0e-4,
            },
            legs,
        }
    }

    /// The 3-leg Delta of docs/model.md §5 (the widely used tutorial geometry: base triangle side
    /// 457.3 mm, effector side 115 mm, arm 112 mm, forearm 232 mm). Its inertial parameters
    /// are **reconstructed** (the source gives none): values of a small desktop Delta
    /// (0.05 kg arms, 0.02 kg forearms, 0.1 kg plate), listed in `docs/model.md`.
    pub fn delta() -> Self {
        let t30 = (std::f64::consts::PI / 6.0).tan();
        let rb = 0.4573 * t30 / 2.0;
        let r = 0.115 * t30 / 2.0;
        let legs = (0..3)
            .map(|i| {
                let b = i as f64 * 2.0 * std::f64::consts::PI / 3.0;
                LegDescription {
                    pivot: [rb * b.cos(), rb * b.sin(), 0.0],
                    azimuth_deg: 120.0 * i as f64,
                    attach: [r * b.cos(), r * b.sin(), 0.0],
                    part: PlatePart::A,
                }
            })
            .collect();
        let l: f64 = 0.112;
        let m_ra = 0.05;
        Self {
            name: "delta".into(),
            rear_arm: l,
            forearm: 0.232,
            plate: PlateDescription::Rigid,
            home: vec![0.0, 0.0, -0.25],
            workspace_min: vec![-0.04, -0.04, -0.30],
            workspace_max: vec![0.04, 0.04, -0.20],
            inertia: InertiaDescription {
                actuator_inertia: 2.0e-4,
                rear_arm_mass: m_ra,
                rear_arm_com: l / 2.0,
                rear_arm_inertia: m_ra * l * l / 3.0,
                forearm_mass: 0.02,
                plate_a_mass: 0.1,
                plate_b_mass: 0.0,
                tool_inertia: 0.0,
            },
            legs,
        }
    }

    /// A built-in by name (`veloce`, `delta`).
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "veloce" => Some(Self::veloce()),
            "delta" => Some(Self::delta()),
            _ => None,
        }
    }

    /// The names of the built-ins, for messages.
    pub const BUILTIN_NAMES: &'static str = "veloce, delta";
}

pub use crate::leg::Leg;

/// Physical inertial parameters, validated (a copy of [`InertiaDescription`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Rotor inertia (kg·m²).
    pub actuator_inertia: f64,
    /// Rear-arm mass (kg).
    pub rear_arm_mass: f64,
    /// Rear-arm centre-of-mass distance (m).
    pub rear_arm_com: f64,
    /// Rear-arm inertia about the actuator axis (kg·m²).
    pub rear_arm_inertia: f64,
    /// Forearm mass (kg).
    pub forearm_mass: f64,
    /// Plate part A mass (kg).
    pub plate_a_mass: f64,
    /// Plate part B mass (kg).
    pub plate_b_mass: f64,
    /// Tool-shaft inertia about z (kg·m²).
    pub tool_inertia: f64,
}

impl From<&InertiaDescription> for Inertia {
    fn from(d: &InertiaDescription) -> Self {
        Self {
            actuator_inertia: d.actuator_inertia,
            rear_arm_mass: d.rear_arm_mass,
            rear_arm_com: d.rear_arm_com,
            rear_arm_inertia: d.rear_arm_inertia,
            forearm_mass: d.forearm_mass,
            plate_a_mass: d.plate_a_mass,
            plate_b_mass: d.plate_b_mass,
            tool_inertia: d.tool_inertia,
        }
    }
}

/// A validated Delta-like robot with `N` legs and `N` degrees of freedom (`N` = 3 or 4).
#[derive(Clone, Debug)]
pub struct Robot<const N: usize> {
    /// The description it was built from.
    pub description: RobotDescription,
    /// Rear-arm length `l` (m).
    pub l: f64,
    /// Forearm length `L` (m).
    pub big_l: f64,
    /// Per-leg constants.
    pub legs: [Leg; N],
    /// Screw constant `k = lead / 2π` (m/rad); 0 for a rigid plate.
    pub k: f64,
    /// Height of part B above part A at α = 0 (m); 0 for a rigid plate.
    pub h0: f64,
    /// Home pose.
    pub home: Vector<N>,
    /// Working box, lower corner.
    pub workspace_min: Vector<N>,
    /// Working box, upper corner.
    pub workspace_max: Vector<N>,
    /// Physical inertial parameters.
    pub inertia: Inertia,
    /// Nominal parameter vector Θ = (m_p, I_p, I_a, m_a r_Ga) of the controllers' model.
    pub theta_nominal: Theta,
    /// Share ρ of the translating mass carried by part B (nominal model).
    pub rho: f64,
    /// The legs' constants one array per quantity, for the per-leg primitives of `leg.rs`.
    pub(crate) lanes: LegLanes<N>,
    /// Sign of `det J_x` at the home pose: the working assembly mode's side of the parallel
    /// singularities.
    pub(crate) home_det_sign: f64,
}

fn positive(field: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ModelError::invalid(field, v, "a finite number > 0"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::invalid(field, v, "a finite number ≥ 0"))
    }
}

fn finite(field: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ModelError::invalid(field, v, "a finite number"))
    }
}

/// Names of the pose coordinates, for messages.
pub(crate) const POSE_NAMES: [&str; 4] = ["x", "y", "z", "alpha"];

fn pose_vec<const N: usize>(field: &str, v: &[f64]) -> Result<Vector<N>, ModelError> {
    if v.len() != N {
        return Err(ModelError::Invalid {
            field: field.to_string(),
            value: format!("{v:?} ({} values)", v.len()),
            allowed: format!("{N} finite values ({})", POSE_NAMES[..N].join(", ")),
        });
    }
    for (i, x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(ModelError::Invalid {
                field: field.to_string(),
                value: format!("{x} in {}", POSE_NAMES[i]),
                allowed: "finite numbers".into(),
            });
        }
    }
    Ok(Vector::<N>::from_column_slice(v))
}

/// A non-finite entry of a leg's 3-vector, named by leg (1-based) and coordinate.
fn leg_vec(field: &str, leg: usize, v: &[f64; 3]) -> Result<(), ModelError> {
    for (c, x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(ModelError::Invalid {
                field: format!("leg.{field}"),
                value: format!("{x} in {} of leg {}", POSE_NAMES[c], leg + 1),
                allowed: "finite numbers (m)".into(),
            });
        }
    }
    Ok(())
}

impl<const N: usize> Robot<N> {
    /// Validates a description and builds the robot.
    ///
    /// Checks: `N` is 3 (rigid plate) or 4 (screw plate), lengths and masses positive, every
    /// number finite, and the geometry assembles: the home pose and the corners of the working
    /// box are reachable, and the home pose is away from singularities.
    pub fn new(desc: RobotDescription) -> Result<Self, ModelError> {
        if desc.legs.len() != N {
            return Err(ModelError::Invalid {
                field: "leg".into(),
                value: format!("{} legs", desc.legs.len()),
                allowed: format!("{N} legs for this robot type"),
            });
        }
        positive("rear_arm", desc.rear_arm)?;
        positive("forearm", desc.forearm)?;
        let (k, h0) = screw_constants::<N>(&desc.plate)?;
        let inert = &desc.inertia;
        check_inertia::<N>(inert)?;
        let (legs, n_b) = legs_of::<N>(&desc)?;
        let (home, wmin, wmax) = working_box::<N>(&desc)?;
        let l = desc.rear_arm;
        let m_fa = inert.forearm_mass;
        let m_p = inert.plate_a_mass + inert.plate_b_mass + N as f64 * m_fa / 2.0;
        let rho = if N == 4 {
            (inert.plate_b_mass + n_b as f64 * m_fa / 2.0) / m_p
        } else {
            0.0
        };
        let theta_nominal = Theta::new(
            m_p,
            if N == 4 { inert.tool_inertia } else { 0.0 },
            inert.actuator_inertia + inert.rear_arm_inertia + m_fa / 2.0 * l * l,
            inert.rear_arm_mass * inert.rear_arm_com + m_fa / 2.0 * l,
        );
        let mut robot = Self {
            lanes: LegLanes::new(&legs, l, desc.forearm, k, h0),
            home_det_sign: 1.0,
            l,
            big_l: desc.forearm,
            legs,
            k,
            h0,
            home,
            workspace_min: wmin,
            workspace_max: wmax,
            inertia: Inertia::from(inert),
            theta_nominal,
            rho,
            description: desc,
        };
        robot.check_assembly()?;
        Ok(robot)
    }

    fn check_assembly(&mut self) -> Result<(), ModelError> {
        let home = self.home;
        let q = self.ik(&home).map_err(|e| ModelError::Assembly {
            message: format!("the home pose is not reachable: {e}"),
        })?;
        let kin = self.kinematics(&q, &home);
        let m = self.singularity_measures(&kin);
        self.home_det_sign = m.det_jx.signum();
        if m.serial < 1e-3 || m.parallel < 1e-4 {
            return Err(ModelError::Assembly {
                message: format!(
                    "the home pose is (near) singular: serial measure {:.3e}, parallel measure {:.3e}",
                    m.serial, m.parallel
                ),
            });
        }
        for corner in 0..(1usize << N) {
            let mut x = Vector::<N>::zeros();
            for i in 0..N {
                x[i] = if corner >> i & 1 == 1 {
                    self.workspace_max[i]
                } else {
                    self.workspace_min[i]
                };
            }
            if let Err(e) = self.ik(&x) {
                return Err(ModelError::Assembly {
                    message: format!("a corner of the working box is not reachable: {e}"),
                });
            }
        }
        Ok(())
    }

    /// Number of legs (= degrees of freedom).
    pub const fn dof(&self) -> usize {
        N
    }

    /// The robot's name.
    pub fn name(&self) -> &str {
        &self.description.name
    }

    /// α of a pose (0 for a 3-DOF robot).
    #[inline(always)]
    pub fn alpha(x: &Vector<N>) -> f64 {
        if N == 4 {
            x[3]
        } else {
            0.0
        }
    }

    /// Whether a pose lies in the working box.
    pub fn in_workspace(&self, x: &Vector<N>) -> bool {
        (0..N).all(|i| x[i] >= self.workspace_min[i] - 1e-12 && x[i] <= self.workspace_max[i] + 1e-12)
    }

    /// Total translating mass of the physical robot (plate parts + forearms), kg.
    pub fn moving_mass(&self) -> f64 {
        self.inertia.plate_a_mass + self.inertia.plate_b_mass + N as f64 * self.inertia.forearm_mass
    }
}

/// A robot of either supported size, as loaded from a name or a file.
#[derive(Clone, Debug)]
pub enum AnyRobot {
    /// A 3-leg, 3-DOF robot (Delta).
    Three(Box<Robot<3>>),
    /// A 4-leg, 4-DOF robot (Veloce).
    Four(Box<Robot<4>>),
}

impl AnyRobot {
    /// Builds from a description, choosing the size from the number of legs.
    pub fn from_description(desc: RobotDescription) -> Result<Self, ModelError> {
        match desc.legs.len() {
            3 => Ok(Self::Three(Box::new(Robot::<3>::new(desc)?))),
            4 => Ok(Self::Four(Box::new(Robot::<4>::new(desc)?))),
            n => Err(ModelError::Invalid {
                field: "leg".into(),
                value: format!("{n} legs"),
                allowed: "3 (rigid plate) or 4 (screw plate)".into(),
            }),
        }
    }

    /// A built-in robot by name (`veloce`, `delta`); robot files are read by
    /// `pkm_sim::robot_file`.
    pub fn builtin(name: &str) -> Option<Self> {
        RobotDescription::builtin(name).map(|d| Self::from_description(d).expect("the built-in robots are valid"))
    }

    /// The description.
    pub fn description(&self) -> &RobotDescription {
        match self {
            Self::Three(r) => &r.description,
            Self::Four(r) => &r.description,
        }
    }
}

/// The screw's `k` (m/rad) and `h0` (m) of the plate (0 for a rigid plate), which must match
/// the number of legs.
fn screw_constants<const N: usize>(plate: &PlateDescription) -> Result<(f64, f64), ModelError> {
    match (plate, N) {
        (PlateDescription::Rigid, 3) => Ok((0.0, 0.0)),
        (PlateDescription::Screw { lead, h0 }, 4) => {
            finite("plate.lead", *lead)?;
            if *lead == 0.0 {
                return Err(ModelError::invalid(
                    "plate.lead",
                    *lead,
                    "a non-zero finite lead (m/rev)",
                ));
            }
            finite("plate.h0", *h0)?;
            Ok((lead / (2.0 * std::f64::consts::PI), *h0))
        }
        (p, _) => Err(ModelError::Invalid {
            field: "plate.kind".into(),
            value: match p {
                PlateDescription::Rigid => "rigid".into(),
                PlateDescription::Screw { .. } => "screw".into(),
            },
            allowed: format!(
                "{} (3 legs: rigid plate, X = (x, y, z); 4 legs: screw plate, X = (x, y, z, α))",
                if N == 3 { "rigid" } else { "screw" }
            ),
        }),
    }
}

/// The inertial parameters: non-negative, the plate's positive, the tool's for a screw plate.
fn check_inertia<const N: usize>(inert: &InertiaDescription) -> Result<(), ModelError> {
    non_negative("inertia.actuator_inertia", inert.actuator_inertia)?;
    non_negative("inertia.rear_arm_mass", inert.rear_arm_mass)?;
    non_negative("inertia.rear_arm_com", inert.rear_arm_com)?;
    non_negative("inertia.rear_arm_inertia", inert.rear_arm_inertia)?;
    non_negative("inertia.forearm_mass", inert.forearm_mass)?;
    positive("inertia.plate_a_mass", inert.plate_a_mass)?;
    non_negative("inertia.plate_b_mass", inert.plate_b_mass)?;
    non_negative("inertia.tool_inertia", inert.tool_inertia)?;
    if N == 4 {
        positive("inertia.tool_inertia", inert.tool_inertia)?;
    } else if inert.plate_b_mass != 0.0 {
        return Err(ModelError::invalid(
            "inertia.plate_b_mass",
            inert.plate_b_mass,
            "0 for a rigid plate",
        ));
    }
    if inert.actuator_inertia + inert.rear_arm_inertia <= 0.0 {
        return Err(ModelError::invalid(
            "inertia.actuator_inertia",
            inert.actuator_inertia,
            "actuator_inertia + rear_arm_inertia > 0 (the arms need inertia)",
        ));
    }
    Ok(())
}

/// The legs of a description, and how many drive plate part B.
fn legs_of<const N: usize>(desc: &RobotDescription) -> Result<([Leg; N], usize), ModelError> {
    let mut legs = [Leg {
        pivot: Vector3::zeros(),
        dir: Vector3::x(),
        attach: Vector3::zeros(),
        sigma: 0.0,
    }; N];
    let mut n_b = 0usize;
    for (i, ld) in desc.legs.iter().enumerate() {
        leg_vec("pivot", i, &ld.pivot)?;
        leg_vec("attach", i, &ld.attach)?;
        if !ld.azimuth_deg.is_finite() {
            return Err(ModelError::Invalid {
                field: "leg.azimuth_deg".into(),
                value: format!("{} for leg {}", ld.azimuth_deg, i + 1),
                allowed: "a finite number (deg)".into(),
            });
        }
        let az = ld.azimuth_deg.to_radians();
        let sigma = match (ld.part, N) {
            (PlatePart::A, _) => 0.0,
            (PlatePart::B, 4) => {
                n_b += 1;
                1.0
            }
            (PlatePart::B, _) => {
                return Err(ModelError::Invalid {
                    field: "leg.part".into(),
                    value: format!("B for leg {}", i + 1),
                    allowed: "A (a rigid plate has one part)".into(),
                })
            }
        };
        legs[i] = Leg {
            pivot: Vector3::from(ld.pivot),
            dir: Vector3::new(az.cos(), az.sin(), 0.0),
            attach: Vector3::from(ld.attach),
            sigma,
        };
    }
    if N == 4 && (n_b == 0 || n_b == 4) {
        return Err(ModelError::Invalid {
            field: "leg.part".into(),
            value: format!("{n_b} legs on part B"),
            allowed: "both parts driven (1 to 3 legs on part B)".into(),
        });
    }
    Ok((legs, n_b))
}

/// The home pose and the working box, home inside it.
fn working_box<const N: usize>(desc: &RobotDescription) -> Result<(Vector<N>, Vector<N>, Vector<N>), ModelError> {
    let home = pose_vec::<N>("home", &desc.home)?;
    let wmin = pose_vec::<N>("workspace_min", &desc.workspace_min)?;
    let wmax = pose_vec::<N>("workspace_max", &desc.workspace_max)?;
    for i in 0..N {
        if wmin[i] > wmax[i] {
            return Err(ModelError::Invalid {
                field: "workspace_min".into(),
                value: format!("{} in {}", wmin[i], POSE_NAMES[i]),
                allowed: format!("≤ workspace_max's {} = {}", POSE_NAMES[i], wmax[i]),
            });
        }
        if !(home[i] >= wmin[i] && home[i] <= wmax[i]) {
            return Err(ModelError::Invalid {
                field: "home".into(),
                value: format!("{} in {}", home[i], POSE_NAMES[i]),
                allowed: format!(
                    "a pose inside the working box: {} in [{}, {}]",
                    POSE_NAMES[i], wmin[i], wmax[i]
                ),
            });
        }
    }
    Ok((home, wmin, wmax))
}
