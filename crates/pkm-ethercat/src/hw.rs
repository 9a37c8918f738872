//! The hardware description (`HW.toml`): which EtherCAT SubDevice drives which joint, its
//! expected identity, and the unit conversions between the drive's integers and the joint's
//! SI values.
//!
//! ```toml
//! [bus]
//! lost_frames = 2          # consecutive cycles without an answer tolerated (default 2)
//! watchdog_ms = 100        # the drives' sync-manager watchdog (default 100 ms)
//! dc = "sync0"             # distributed clocks, SYNC0 at the loop's period ("off": none)
//!
//! [[axis]]
//! name = "q1"
//! position = 0             # place on the ring, from 0 (or `alias = 0x1001`)
//! vendor = 0x00000ABC      # expected identity (SII / 0x1018)
//! product = 0x00001234
//! counts_per_rev = 20000   # encoder counts per motor revolution
//! gear_ratio = 1.0         # motor revolutions per joint revolution
//! sign = 1                 # +1 or -1: joint angle direction against the encoder's
//! zero_offset = 0          # encoder counts at joint angle 0
//! rated_torque = 127.0     # motor's rated torque (N·m): 0x6076, the unit of 0x6071/0x6077
//! torque_limit = 20.0      # motor torque limit written into the drive (N·m): 0x6072
//! ```
//!
//! Torques and the limit are the motor's (what the drive knows); the joint's torque is
//! `sign · gear_ratio · motor torque`.

use std::f64::consts::TAU;

use pkm_sim::scenario::{dotted, from_toml_located, locate_path, ScenarioError};
use serde::Deserialize;

/// A hardware file problem: a located one-line error (file:line, key, value, allowed), or a
/// file that cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HwError {
    /// Syntax, an unknown key, a value out of range: located in the file.
    #[error(transparent)]
    Located(#[from] ScenarioError),
    /// The file could not be read.
    #[error("{file}: cannot read the hardware file: {message}")]
    Unreadable {
        /// File.
        file: String,
        /// The OS error in words.
        message: String,
    },
}

/// Where an axis' SubDevice is on the bus.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SubDeviceAddr {
    /// Place on the ring, from 0 (auto-increment position).
    Position(u16),
    /// Station alias (the SubDevice's configured alias, SII word 4).
    Alias(u16),
}

impl std::fmt::Display for SubDeviceAddr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SubDeviceAddr::Position(p) => write!(f, "position {p}"),
            SubDeviceAddr::Alias(a) => write!(f, "alias {a:#06x}"),
        }
    }
}

/// One axis: a joint driven by a CiA 402 drive in cyclic synchronous torque mode.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// Name, for messages.
    pub name: String,
    /// The SubDevice.
    pub subdevice: SubDeviceAddr,
    /// Expected vendor id.
    pub vendor: u32,
    /// Expected product code.
    pub product: u32,
    /// Encoder counts per motor revolution.
    pub counts_per_rev: u32,
    /// Motor revolutions per joint revolution.
    pub gear_ratio: f64,
    /// +1 or -1.
    pub sign: i8,
    /// Encoder counts at joint angle 0.
    pub zero_offset: i64,
    /// Motor rated torque (N·m).
    pub rated_torque: f64,
    /// Motor torque limit written into the drive (N·m).
    pub torque_limit: f64,
}

/// The whole hardware description.
#[derive(Clone, Debug, PartialEq)]
pub struct Hardware {
    /// The file it was read from (for messages).
    pub origin: String,
    /// Axes, in joint order.
    pub axes: Vec<Axis>,
    /// Consecutive cycles without an answer tolerated before the run stops.
    pub lost_frames: u32,
    /// The drives' sync-manager (process data) watchdog (ms): a drive that receives no
    /// process data for this long leaves OP and takes the power off its motor by itself.
    pub watchdog_ms: u32,
    /// How the drives are synchronised (`bus.dc`).
    pub dc: DcMode,
    text: String,
}

/// How the drives are synchronised (`bus.dc`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DcMode {
    /// `"sync0"` (the default): distributed clocks, SYNC0 on every drive at the loop's period,
    /// the system time distributed with every exchange; a drive without a distributed clock
    /// is refused.
    Sync0,
    /// `"off"`: no SYNC0, the drives run sync-manager-synchronous (free run).
    Off,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    bus: BusSection,
    #[serde(default)]
    axis: Vec<AxisEntry>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct BusSection {
    lost_frames: Option<i64>,
    watchdog_ms: Option<i64>,
    dc: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisEntry {
    name: Option<String>,
    position: Option<i64>,
    alias: Option<i64>,
    vendor: i64,
    product: i64,
    counts_per_rev: i64,
    gear_ratio: f64,
    sign: i64,
    zero_offset: i64,
    rated_torque: f64,
    torque_limit: f64,
}

/// The largest number of axes a file may describe.
pub const MAX_AXES: usize = 16;
/// What `bus.dc` allows.
pub const DC_ALLOWED: &str =
    "\"sync0\" (distributed clocks, SYNC0 at the loop's period) or \"off\" (sync-manager-synchronous)";
/// The largest `lost_frames`.
pub const MAX_LOST_FRAMES: i64 = 1000;
/// The largest `watchdog_ms` (the ESC's 16-bit watchdog time in 100 µs units).
pub const MAX_WATCHDOG_MS: i64 = 6553;

impl Hardware {
    /// Reads and checks a hardware file.
    pub fn load(path: &std::path::Path) -> Result<Hardware, HwError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| HwError::Unreadable {
            file: origin.clone(),
            message: pkm_sim::scenario::io_words(&e),
        })?;
        Hardware::from_str(&text, &origin)
    }

    /// Parses and checks a hardware description's text from `origin` (a file name).
    pub fn from_str(text: &str, origin: &str) -> Result<Hardware, HwError> {
        let f: File = from_toml_located(text, origin)?;
        let bad = |path: &[&str], value: &dyn std::fmt::Display, allowed: &str| -> HwError {
            HwError::Located(ScenarioError::Invalid {
                file: origin.into(),
                line: line_of(text, path),
                key: dotted(path),
                value: value.to_string(),
                allowed: allowed.into(),
            })
        };
        if f.axis.is_empty() || f.axis.len() > MAX_AXES {
            return Err(bad(
                &["axis"],
                &format!("{} axes", f.axis.len()),
                &format!("1 to {MAX_AXES} [[axis]] tables"),
            ));
        }
        let lost_frames = match f.bus.lost_frames {
            None => 2,
            Some(v) if (0..=MAX_LOST_FRAMES).contains(&v) => v as u32,
            Some(v) => return Err(bad(&["bus", "lost_frames"], &v, &format!("0 to {MAX_LOST_FRAMES}"))),
        };
        let watchdog_ms = match f.bus.watchdog_ms {
            None => 100,
            Some(v) if (1..=MAX_WATCHDOG_MS).contains(&v) => v as u32,
            Some(v) => return Err(bad(&["bus", "watchdog_ms"], &v, &format!("1 to {MAX_WATCHDOG_MS}"))),
        };
        let dc = match f.bus.dc.as_deref() {
            None | Some("sync0") => DcMode::Sync0,
            Some("off") => DcMode::Off,
            Some(v) => return Err(bad(&["bus", "dc"], &format!("\"{v}\""), DC_ALLOWED)),
        };
        let mut axes = Vec::with_capacity(f.axis.len());
        for (i, a) in f.axis.into_iter().enumerate() {
            axes.push(axis_of(i, a, &bad)?);
        }
        // two axes on one SubDevice
        for i in 0..axes.len() {
            for j in 0..i {
                if axes[i].subdevice == axes[j].subdevice {
                    let key = match axes[i].subdevice {
                        SubDeviceAddr::Position(_) => "position",
                        SubDeviceAddr::Alias(_) => "alias",
                    };
                    let at = format!("axis[{i}]");
                    return Err(bad(
                        &[at.as_str(), key],
                        &axes[i].subdevice,
                        &format!("a SubDevice no other axis uses (axis[{j}] has it)"),
                    ));
                }
            }
        }
        Ok(Hardware {
            origin: origin.into(),
            axes,
            lost_frames,
            watchdog_ms,
            dc,
            text: text.into(),
        })
    }

    /// Checks that the file describes `n` axes (the robot's joints), as a located error.
    pub fn check_joints(&self, n: usize) -> Result<(), HwError> {
        if self.axes.len() == n {
            return Ok(());
        }
        Err(HwError::Located(ScenarioError::Invalid {
            file: self.origin.clone(),
            line: line_of(&self.text, &["axis"]),
            key: "axis".into(),
            value: format!("{} axes", self.axes.len()),
            allowed: format!("{n} axes, one per joint of the robot"),
        }))
    }

    /// A one-line located error about the bus' `key` (its line, or the file's when the key
    /// is not written): a check against the bus.
    pub fn bus_error(&self, key: &str, value: impl std::fmt::Display, allowed: &str) -> HwError {
        HwError::Located(ScenarioError::Invalid {
            file: self.origin.clone(),
            line: line_of(&self.text, &["bus", key]),
            key: format!("bus.{key}"),
            value: value.to_string(),
            allowed: allowed.into(),
        })
    }

    /// A one-line located error about axis `i`'s key (for checks against the bus: a missing
    /// SubDevice, a wrong identity).
    pub fn axis_error(&self, i: usize, key: &str, value: impl std::fmt::Display, allowed: &str) -> HwError {
        let at = format!("axis[{i}]");
        let path = [at.as_str(), key];
        HwError::Located(ScenarioError::Invalid {
            file: self.origin.clone(),
            line: line_of(&self.text, &path),
            key: dotted(&path),
            value: value.to_string(),
            allowed: allowed.into(),
        })
    }
}

/// The line of a key path whose first segment may index an array of tables (`axis[2]`);
/// other paths go to the scenario locator.
fn line_of(text: &str, path: &[&str]) -> Option<usize> {
    let first = path.first()?;
    let Some((name, rest)) = first.split_once('[') else {
        return locate_path(text, path);
    };
    let idx: usize = rest.trim_end_matches(']').parse().ok()?;
    let doc = text.parse::<toml_edit::ImDocument<String>>().ok()?;
    let tables = doc.get(name)?.as_array_of_tables()?;
    let table = tables.get(idx)?;
    let span = path
        .get(1)
        .and_then(|k| table.get_key_value(k))
        .and_then(|(k, _)| k.span())
        .or_else(|| table.span())?;
    Some(text[..span.start.min(text.len())].matches('\n').count() + 1)
}

impl Axis {
    /// One line: the SubDevice, its identity and the units.
    pub fn summary(&self) -> String {
        format!(
            "{}: {} (vendor {:#010x}, product {:#010x}), {} counts/rev, gear {}, sign {:+}, zero at {} counts, rated {} N·m, limit {} N·m ({} ‰)",
            self.name,
            self.subdevice,
            self.vendor,
            self.product,
            self.counts_per_rev,
            self.gear_ratio,
            self.sign,
            self.zero_offset,
            self.rated_torque,
            self.torque_limit,
            self.torque_limit_permille()
        )
    }

    /// Encoder counts per joint radian.
    #[inline]
    fn counts_per_rad(&self) -> f64 {
        self.counts_per_rev as f64 * self.gear_ratio / TAU
    }

    /// Joint angle (rad) from the drive's position actual value (0x6064, counts).
    #[inline]
    pub fn counts_to_rad(&self, counts: i32) -> f64 {
        self.sign as f64 * (counts as i64 - self.zero_offset) as f64 / self.counts_per_rad()
    }

    /// The position actual value (counts) of a joint angle (rad), rounded; saturates at the
    /// 32-bit range.
    #[inline]
    pub fn rad_to_counts(&self, q: f64) -> i32 {
        let c = (self.sign as f64 * q * self.counts_per_rad()).round() + self.zero_offset as f64;
        c.clamp(i32::MIN as f64, i32::MAX as f64) as i32
    }

    /// Joint speed (rad/s) from the drive's velocity actual value (0x606C, counts/s).
    #[inline]
    pub fn counts_per_s_to_rad_per_s(&self, v: i32) -> f64 {
        self.sign as f64 * v as f64 / self.counts_per_rad()
    }

    /// The velocity actual value (counts/s) of a joint speed (rad/s), rounded, saturating.
    #[inline]
    pub fn rad_per_s_to_counts_per_s(&self, w: f64) -> i32 {
        (self.sign as f64 * w * self.counts_per_rad())
            .round()
            .clamp(i32::MIN as f64, i32::MAX as f64) as i32
    }

    /// The torque limit in per mille of the rated torque (0x6072).
    #[inline]
    pub fn torque_limit_permille(&self) -> u16 {
        (self.torque_limit * 1000.0 / self.rated_torque)
            .round()
            .clamp(1.0, 32767.0) as u16
    }

    /// The rated torque in mN·m (0x6076).
    #[inline]
    pub fn rated_torque_mnm(&self) -> u32 {
        (self.rated_torque * 1000.0).round() as u32
    }

    /// The target torque (0x6071, per mille of the rated motor torque) for a joint torque
    /// (N·m), rounded and held within the torque limit; a non-finite torque gives 0.
    #[inline]
    pub fn torque_to_permille(&self, tau_joint: f64) -> i16 {
        let motor = tau_joint / (self.sign as f64 * self.gear_ratio);
        let p = (motor * 1000.0 / self.rated_torque).round();
        if !p.is_finite() {
            return 0;
        }
        let lim = self.torque_limit_permille() as f64;
        p.clamp(-lim, lim) as i16
    }

    /// The joint torque (N·m) of a torque value in per mille of the rated motor torque
    /// (0x6071 / 0x6077).
    #[inline]
    pub fn permille_to_torque(&self, permille: i16) -> f64 {
        self.sign as f64 * self.gear_ratio * permille as f64 * self.rated_torque / 1000.0
    }
}

/// A located error of the hardware file: (key path, value, what is allowed).
type Bad<'b> = &'b dyn Fn(&[&str], &dyn std::fmt::Display, &str) -> HwError;

/// The checked axis `i` of the file.
fn axis_of(i: usize, a: AxisEntry, bad: Bad) -> Result<Axis, HwError> {
    let at = format!("axis[{i}]");
    let k = |key: &'static str| [at.as_str(), key];
    let u16_of =
        |key: &'static str, v: i64| u16::try_from(v).map_err(|_| bad(&k(key), &v, "an integer from 0 to 65535"));
    let subdevice = match (a.position, a.alias) {
        (Some(p), None) => SubDeviceAddr::Position(u16_of("position", p)?),
        (None, Some(al)) => SubDeviceAddr::Alias(u16_of("alias", al)?),
        (Some(p), Some(_)) => return Err(bad(&k("alias"), &p, "one of `position` or `alias`, not both")),
        (None, None) => {
            return Err(bad(
                &[at.as_str()],
                &"no SubDevice",
                "a `position` (from 0) or an `alias`",
            ))
        }
    };
    let u32_of =
        |key: &'static str, v: i64| u32::try_from(v).map_err(|_| bad(&k(key), &v, "an integer from 0 to 0xFFFFFFFF"));
    let vendor = u32_of("vendor", a.vendor)?;
    let product = u32_of("product", a.product)?;
    let counts_per_rev = match u32::try_from(a.counts_per_rev) {
        Ok(c) if c > 0 && c <= 1 << 30 => c,
        _ => {
            return Err(bad(
                &k("counts_per_rev"),
                &a.counts_per_rev,
                "an integer from 1 to 2^30",
            ))
        }
    };
    if !(a.gear_ratio.is_finite() && a.gear_ratio > 0.0 && a.gear_ratio <= 1e4) {
        return Err(bad(&k("gear_ratio"), &a.gear_ratio, "a finite value > 0 and ≤ 10000"));
    }
    let sign = match a.sign {
        1 => 1,
        -1 => -1,
        v => return Err(bad(&k("sign"), &v, "1 or -1")),
    };
    if a.zero_offset < i32::MIN as i64 || a.zero_offset > i32::MAX as i64 {
        return Err(bad(
            &k("zero_offset"),
            &a.zero_offset,
            "an integer in the 32-bit range of 0x6064",
        ));
    }
    // 0x6076 is u32 in mN·m
    if !(a.rated_torque.is_finite() && a.rated_torque >= 0.001 && a.rated_torque <= 4.0e6) {
        return Err(bad(
            &k("rated_torque"),
            &a.rated_torque,
            "a value from 0.001 to 4e6 N·m",
        ));
    }
    // 0x6072 is u16 in per mille of the rated torque, and a limit of 0 would hold the
    // joint torque-free: refuse it
    let max_limit = a.rated_torque * 32.767;
    if !(a.torque_limit.is_finite() && a.torque_limit > 0.0 && a.torque_limit <= max_limit) {
        return Err(bad(
            &k("torque_limit"),
            &a.torque_limit,
            &format!("a value > 0 and ≤ 32.767 × rated_torque ({max_limit} N·m)"),
        ));
    }
    if a.torque_limit * 1000.0 / a.rated_torque < 0.5 {
        return Err(bad(
            &k("torque_limit"),
            &a.torque_limit,
            &format!("at least 1 ‰ of rated_torque ({} N·m)", a.rated_torque / 1000.0),
        ));
    }
    Ok(Axis {
        name: a.name.unwrap_or_else(|| format!("axis {}", i + 1)),
        subdevice,
        vendor,
        product,
        counts_per_rev,
        gear_ratio: a.gear_ratio,
        sign,
        zero_offset: a.zero_offset,
        rated_torque: a.rated_torque,
        torque_limit: a.torque_limit,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[bus]
lost_frames = 3

[[axis]]
name = "q1"
position = 0
vendor = 0x00000ABC
product = 0x1234
counts_per_rev = 20000
gear_ratio = 1.0
sign = 1
zero_offset = 0
rated_torque = 127.0
torque_limit = 20.0

[[axis]]
alias = 0x1002
vendor = 0x00000ABC
product = 0x1234
counts_per_rev = 4096
gear_ratio = 10.0
sign = -1
zero_offset = 1000
rated_torque = 2.5
torque_limit = 5.0
"#;

    fn err(text: &str) -> String {
        Hardware::from_str(text, "HW.toml").unwrap_err().to_string()
    }

    #[test]
    fn a_good_file_reads() {
        let hw = Hardware::from_str(GOOD, "HW.toml").unwrap();
        assert_eq!(hw.axes.len(), 2);
        assert_eq!(hw.lost_frames, 3);
        assert_eq!(hw.watchdog_ms, 100, "the default");
        assert_eq!(hw.dc, DcMode::Sync0, "the default");
        assert_eq!(hw.axes[0].subdevice, SubDeviceAddr::Position(0));
        assert_eq!(hw.axes[1].subdevice, SubDeviceAddr::Alias(0x1002));
        assert_eq!(hw.axes[1].name, "axis 2");
        assert_eq!(hw.axes[0].vendor, 0xABC);
        assert_eq!(hw.axes[1].torque_limit_permille(), 2000);
        assert_eq!(hw.axes[0].rated_torque_mnm(), 127_000);
        assert!(hw.check_joints(2).is_ok());
        assert_eq!(
            hw.check_joints(4).unwrap_err().to_string(),
            "HW.toml:5: invalid value for `axis`: 2 axes (allowed: 4 axes, one per joint of the robot)"
        );
    }

    #[test]
    fn bad_values_are_located() {
        let e = err(&GOOD.replace("sign = -1", "sign = 2"));
        assert_eq!(e, "HW.toml:23: invalid value for `axis[1].sign`: 2 (allowed: 1 or -1)");
        let e = err(&GOOD.replace("counts_per_rev = 4096", "counts_per_rev = 0"));
        assert!(
            e.starts_with("HW.toml:21: invalid value for `axis[1].counts_per_rev`: 0"),
            "{e}"
        );
        let e = err(&GOOD.replace("torque_limit = 20.0", "torque_limit = -1.0"));
        assert!(
            e.starts_with("HW.toml:15: invalid value for `axis[0].torque_limit`: -1"),
            "{e}"
        );
        let e = err(&GOOD.replace("gear_ratio = 10.0", "gear_ratio = nan"));
        assert!(
            e.starts_with("HW.toml:22: invalid value for `axis[1].gear_ratio`: NaN"),
            "{e}"
        );
        let e = err(&GOOD.replace("position = 0", "position = 70000"));
        assert!(
            e.starts_with("HW.toml:7: invalid value for `axis[0].position`: 70000"),
            "{e}"
        );
        let e = err(&GOOD.replace("lost_frames = 3", "lost_frames = -3"));
        assert!(
            e.starts_with("HW.toml:3: invalid value for `bus.lost_frames`: -3"),
            "{e}"
        );
        let e = err(&GOOD.replace("lost_frames = 3", "lost_frames = 3\nwatchdog_ms = 0"));
        assert!(
            e.starts_with("HW.toml:4: invalid value for `bus.watchdog_ms`: 0"),
            "{e}"
        );
        let hw = Hardware::from_str(&GOOD.replace("lost_frames = 3", "watchdog_ms = 250"), "HW.toml").unwrap();
        assert_eq!((hw.lost_frames, hw.watchdog_ms), (2, 250));
        let hw = Hardware::from_str(&GOOD.replace("lost_frames = 3", "dc = \"off\""), "HW.toml").unwrap();
        assert_eq!(hw.dc, DcMode::Off);
        let e = err(&GOOD.replace("lost_frames = 3", "dc = \"sync1\""));
        assert!(e.starts_with("HW.toml:3: invalid value for `bus.dc`: \"sync1\""), "{e}");
        assert!(e.contains("\"sync0\""), "{e}");
        let e = err(&GOOD.replace("alias = 0x1002", "position = 0"));
        assert!(
            e.starts_with("HW.toml:18: invalid value for `axis[1].position`: position 0"),
            "{e}"
        );
        assert!(e.contains("axis[0] has it"), "{e}");
        let e = err(&GOOD.replace("alias = 0x1002\n", ""));
        assert!(
            e.starts_with("HW.toml:17: invalid value for `axis[1]`: no SubDevice"),
            "{e}"
        );
        let e = err("[bus]\n");
        assert!(e.contains("`axis`: 0 axes"), "{e}");
    }

    #[test]
    fn syntax_and_unknown_keys_are_located() {
        let e = err(&GOOD.replace("zero_offset = 0\n", "zero_offset = 0\nzero_ofset = 1\n"));
        assert!(e.starts_with("HW.toml:14:1: unknown field `zero_ofset`"), "{e}");
        let e = err(&GOOD.replace(
            "vendor = 0x00000ABC\nproduct = 0x1234\ncounts_per_rev = 20000",
            "vendor = \"abc\"\nproduct = 0x1234\ncounts_per_rev = 20000",
        ));
        assert!(e.starts_with("HW.toml:8:"), "{e}");
        assert!(e.contains("invalid type"), "{e}");
        let e = err(&GOOD.replace("rated_torque = 127.0\n", ""));
        assert!(e.contains("missing field `rated_torque`"), "{e}");
        assert!(!e.contains('\n'));
    }

    #[test]
    fn unreadable_file_is_named() {
        let e = Hardware::load(std::path::Path::new("/nonexistent/HW.toml")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "/nonexistent/HW.toml: cannot read the hardware file: No such file or directory"
        );
    }

    fn axis(gear: f64, sign: i8, zero: i64) -> Axis {
        Axis {
            name: "a".into(),
            subdevice: SubDeviceAddr::Position(0),
            vendor: 0,
            product: 0,
            counts_per_rev: 20000,
            gear_ratio: gear,
            sign,
            zero_offset: zero,
            rated_torque: 127.0,
            torque_limit: 127.0,
        }
    }

    #[test]
    fn counts_and_radians() {
        let a = axis(1.0, 1, 0);
        assert_eq!(a.rad_to_counts(TAU), 20000);
        assert_eq!(a.rad_to_counts(-TAU / 4.0), -5000);
        assert!((a.counts_to_rad(5000) - TAU / 4.0).abs() < 1e-15);
        // gear, sign and offset
        let b = axis(10.0, -1, 1234);
        assert_eq!(b.rad_to_counts(0.0), 1234);
        assert_eq!(b.rad_to_counts(TAU), 1234 - 200_000);
        assert!((b.counts_to_rad(1234 - 100_000) - TAU / 2.0).abs() < 1e-12);
        // the round trip is within half a count for any angle
        for k in -1000..=1000 {
            let q = k as f64 * 0.0123;
            for x in [&a, &b] {
                let back = x.counts_to_rad(x.rad_to_counts(q));
                assert!((back - q).abs() <= 0.5 / x.counts_per_rad() + 1e-12, "{q} {back}");
            }
        }
        // speeds
        assert_eq!(b.rad_per_s_to_counts_per_s(1.0), -(200_000.0 / TAU).round() as i32);
        assert!((a.counts_per_s_to_rad_per_s(20000) - TAU).abs() < 1e-12);
        // saturation, not wrap-around
        assert_eq!(a.rad_to_counts(1e12), i32::MAX);
        assert_eq!(a.rad_to_counts(-1e12), i32::MIN);
    }

    #[test]
    fn torque_per_mille() {
        let a = axis(1.0, 1, 0);
        assert_eq!(a.torque_to_permille(12.7), 100);
        assert_eq!(a.torque_to_permille(-127.0), -1000);
        assert!((a.permille_to_torque(100) - 12.7).abs() < 1e-12);
        // gear and sign: a joint torque needs gear times less motor torque, sign flipped
        let mut b = axis(10.0, -1, 0);
        b.rated_torque = 2.0;
        b.torque_limit = 4.0;
        assert_eq!(b.torque_limit_permille(), 2000);
        assert_eq!(b.torque_to_permille(10.0), -500);
        assert!((b.permille_to_torque(-500) - 10.0).abs() < 1e-12);
        // the drive's limit holds
        assert_eq!(b.torque_to_permille(1e9), -2000);
        assert_eq!(b.torque_to_permille(-1e9), 2000);
        assert_eq!(b.torque_to_permille(f64::NAN), 0);
        // quantisation: the round trip is within half a per mille of the rated torque
        for k in -400..=400 {
            let t = k as f64 * 0.0987;
            let back = b.permille_to_torque(b.torque_to_permille(t));
            assert!(
                (back - t).abs() <= 0.5e-3 * b.rated_torque * b.gear_ratio + 1e-12,
                "{t} {back}"
            );
        }
    }
}
