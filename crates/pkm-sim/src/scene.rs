//! The geometry the 3D viewer draws: the legs, the plate and the display settings of a robot.

use pkm_model::{AnyRobot, ModelError, PlateDescription, Robot, RobotDescription};
use serde::{Deserialize, Serialize};

/// One leg of the scene (base frame, m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneLeg {
    /// Actuator pivot `A_i`.
    pub pivot: [f64; 3],
    /// Unit direction `e_i` of the rear arm at `q_i = 0`.
    pub dir: [f64; 3],
    /// Unit actuator axis `e_z × e_i` (the elbow and plate joints of the forearm
    /// parallelogram are parallel to it).
    pub axis: [f64; 3],
    /// Attachment offset `c_i` of the forearm's lower end from `P`.
    pub attach: [f64; 3],
    /// Plate part the leg drives: `"A"` or `"B"`.
    pub part: String,
}

/// The travelling plate of the scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenePlate {
    /// `"rigid"` or `"screw"`.
    pub kind: String,
    /// Screw constant `k = lead / 2π` (m/rad); 0 for a rigid plate.
    pub k: f64,
    /// Height of part B above part A at α = 0 (m); 0 for a rigid plate.
    pub h0: f64,
}

/// Sizes of the drawn parts (m). The description gives the kinematics (points and lengths);
/// these are display choices derived from it, listed in `docs/replay.md`. The width of a
/// forearm parallelogram does not enter the kinematics (the parallelograms only keep the plate
/// level), so it is drawn as `min(0.3 l, smallest plate attachment radius)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneDisplay {
    /// Distance between the two rods of a forearm parallelogram.
    pub rod_spacing: f64,
    /// Radius of a forearm rod.
    pub rod_radius: f64,
    /// Width of a rear arm.
    pub arm_width: f64,
    /// Radius of an actuator.
    pub motor_radius: f64,
    /// Length of an actuator along its axis.
    pub motor_length: f64,
    /// Radius of a joint ball.
    pub joint_radius: f64,
    /// Thickness of a plate part.
    pub plate_thickness: f64,
    /// Radius of a plate part's hub.
    pub hub_radius: f64,
    /// Length of the tool below part A.
    pub tool_length: f64,
    /// Radius of the base plate.
    pub base_radius: f64,
    /// Height of the base plate's lower face.
    pub base_z: f64,
}

/// The robot as the page draws it, built from the description.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneGeometry {
    /// Robot name.
    pub name: String,
    /// Degrees of freedom = legs.
    pub dof: usize,
    /// Rear-arm length `l` (m).
    pub rear_arm: f64,
    /// Forearm length `L` (m).
    pub forearm: f64,
    /// The plate.
    pub plate: ScenePlate,
    /// The legs, in order.
    pub legs: Vec<SceneLeg>,
    /// Home pose.
    pub home: Vec<f64>,
    /// Working box, lower corner (m, rad).
    pub workspace_min: Vec<f64>,
    /// Working box, upper corner (m, rad).
    pub workspace_max: Vec<f64>,
    /// Sizes of the drawn parts.
    pub display: SceneDisplay,
}

/// The scene of a validated robot.
pub fn scene_geometry<const N: usize>(robot: &Robot<N>) -> SceneGeometry {
    let l = robot.l;
    let legs: Vec<SceneLeg> = robot
        .legs
        .iter()
        .map(|leg| {
            let axis = nalgebra::Vector3::z().cross(&leg.dir).normalize();
            SceneLeg {
                pivot: leg.pivot.into(),
                dir: leg.dir.into(),
                axis: axis.into(),
                attach: leg.attach.into(),
                part: if leg.sigma > 0.5 { "B" } else { "A" }.into(),
            }
        })
        .collect();
    let attach_min = robot
        .legs
        .iter()
        .map(|g| g.attach.xy().norm())
        .fold(f64::INFINITY, f64::min);
    let rod_spacing = if attach_min > 1e-9 {
        (0.3 * l).min(attach_min)
    } else {
        0.3 * l
    };
    let motor_radius = 0.18 * l;
    let pivot_radius = robot.legs.iter().map(|g| g.pivot.xy().norm()).fold(0.0, f64::max);
    let pivot_top = robot.legs.iter().map(|g| g.pivot.z).fold(f64::NEG_INFINITY, f64::max);
    let plate = match robot.description.plate {
        PlateDescription::Rigid => ScenePlate {
            kind: "rigid".into(),
            k: 0.0,
            h0: 0.0,
        },
        PlateDescription::Screw { .. } => ScenePlate {
            kind: "screw".into(),
            k: robot.k,
            h0: robot.h0,
        },
    };
    SceneGeometry {
        name: robot.name().to_string(),
        dof: N,
        rear_arm: l,
        forearm: robot.big_l,
        plate,
        legs,
        home: robot.home.iter().copied().collect(),
        workspace_min: robot.workspace_min.iter().copied().collect(),
        workspace_max: robot.workspace_max.iter().copied().collect(),
        display: SceneDisplay {
            rod_spacing,
            rod_radius: 0.02 * l,
            arm_width: 0.12 * l,
            motor_radius,
            motor_length: 0.45 * l,
            joint_radius: 0.05 * l,
            plate_thickness: 0.06 * l,
            hub_radius: if attach_min > 1e-9 {
                (0.45 * attach_min).min(0.25 * l)
            } else {
                0.25 * l
            },
            tool_length: 0.4 * l,
            base_radius: pivot_radius + 0.5 * l,
            base_z: pivot_top + 1.3 * motor_radius,
        },
    }
}

pub(crate) fn scene_of(robot: &RobotDescription) -> Result<SceneGeometry, ModelError> {
    Ok(match AnyRobot::from_description(robot.clone())? {
        AnyRobot::Three(r) => scene_geometry(&*r),
        AnyRobot::Four(r) => scene_geometry(&*r),
    })
}
