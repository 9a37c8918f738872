//! Virtual drives (test support): a ring of virtual CiA 402 SubDevices that answers EtherCAT
//! frames on a raw socket and drives pkm's simulated robot from the torques it receives.
//!
//! The plant advances one control period per process-data frame in which every drive was in
//! OP and operation enabled, so a run against the virtual drives is deterministic whatever the
//! timing of the frames. Faults can be injected at a given plant step (a drive fault, a
//! SubDevice dropping to SAFE-OP, a wrong working counter, the link going down).

pub mod esc;
mod sii;

use pkm_control::JointState;
use pkm_plant::SimPlant;
use pkm_rt::{Command, Measurement, RobotInterface};

use crate::cia402::State;
use crate::hw::{Axis, Hardware, SubDeviceAddr};
use crate::sdo::Inputs;
pub use crate::socket::RawSocket;
pub use esc::{DcConfig, Esc, Identity, Sync0};

/// A fault to inject at plant step `at`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// Drive `axis` raises a fault with error code `code` (0x603F).
    Drive {
        /// Plant step.
        at: u64,
        /// Axis (ring position).
        axis: usize,
        /// Error code.
        code: u16,
    },
    /// SubDevice `axis` drops to SAFE-OP (AL status code 0x001B, sync manager watchdog).
    SafeOp {
        /// Plant step.
        at: u64,
        /// Axis.
        axis: usize,
    },
    /// SubDevice `axis` stops counting the working counter of process data.
    Wkc {
        /// Plant step.
        at: u64,
        /// Axis.
        axis: usize,
    },
    /// The bus' link goes down (the serve loop sets its interface down and stops).
    LinkDown {
        /// Plant step.
        at: u64,
    },
}

impl Fault {
    /// Parses `drive:STEP:AXIS:CODE`, `safeop:STEP:AXIS`, `wkc:STEP:AXIS` or `linkdown:STEP`.
    pub fn parse(s: &str) -> Result<Fault, String> {
        let p: Vec<&str> = s.split(':').collect();
        let num = |x: &str| -> Result<u64, String> {
            let r = match x.strip_prefix("0x") {
                Some(h) => u64::from_str_radix(h, 16),
                None => x.parse(),
            };
            r.map_err(|_| format!("--fault {s}: `{x}` is not a number"))
        };
        match p.as_slice() {
            ["drive", at, axis, code] => Ok(Fault::Drive {
                at: num(at)?,
                axis: num(axis)? as usize,
                code: num(code)? as u16,
            }),
            ["safeop", at, axis] => Ok(Fault::SafeOp {
                at: num(at)?,
                axis: num(axis)? as usize,
            }),
            ["wkc", at, axis] => Ok(Fault::Wkc {
                at: num(at)?,
                axis: num(axis)? as usize,
            }),
            ["linkdown", at] => Ok(Fault::LinkDown { at: num(at)? }),
            _ => Err(format!(
                "--fault {s}: allowed drive:STEP:AXIS:CODE, safeop:STEP:AXIS, wkc:STEP:AXIS, linkdown:STEP"
            )),
        }
    }
}

/// What one frame did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameOutcome {
    /// The plant advanced one period.
    pub advanced: bool,
    /// A link-down fault is due: the serve loop takes the link down.
    pub link_down: bool,
}

/// The ring of virtual drives and the simulated robot behind them.
pub struct VirtualBus<const N: usize> {
    /// The SubDevices in ring order.
    pub escs: Vec<Esc>,
    axes: Vec<Axis>,
    plant: SimPlant<N>,
    /// Plant steps taken.
    pub step: u64,
    /// Frames processed.
    pub frames: u64,
    faults: Vec<Fault>,
    last: Option<Measurement<N>>,
    applied: [i16; N],
    ts_ns: u64,
}

/// The virtual identity of axis `i` of a hardware file (its expected identity, serial i+1).
pub fn identity(axis: &Axis, i: usize) -> Identity {
    Identity {
        vendor: axis.vendor,
        product: axis.product,
        revision: 1,
        serial: i as u32 + 1,
        alias: match axis.subdevice {
            SubDeviceAddr::Alias(a) => a,
            SubDeviceAddr::Position(_) => 0,
        },
    }
}

impl<const N: usize> VirtualBus<N> {
    /// `drives` virtual drives (normally the hardware file's axes; fewer to test a missing
    /// SubDevice) in the file's order, on `plant`.
    pub fn new(
        hw: &Hardware,
        drives: usize,
        mut plant: SimPlant<N>,
        ts: f64,
        faults: Vec<Fault>,
    ) -> Result<Self, String> {
        if hw.axes.len() != N {
            return Err(format!(
                "{}: {} axes for a robot with {N} joints",
                hw.origin,
                hw.axes.len()
            ));
        }
        if drives > N {
            return Err(format!("{drives} drives for a robot with {N} joints"));
        }
        let ts_ns = (ts * 1e9).round() as u64;
        let dc = DcConfig {
            period_ns: u32::try_from(ts_ns).map_err(|_| format!("a period of {ts} s: allowed up to 4.29 s"))?,
            ..DcConfig::default()
        };
        let escs = (0..drives)
            .map(|i| {
                let mut e = Esc::new(identity(&hw.axes[i], i), i + 1 == drives);
                e.set_dc(dc);
                e
            })
            .collect();
        let first = plant
            .start(std::time::Duration::from_secs(1))
            .map_err(|e| format!("the simulated robot: {e}"))?;
        let mut bus = VirtualBus {
            escs,
            axes: hw.axes.clone(),
            plant,
            step: 0,
            frames: 0,
            faults,
            last: Some(first),
            applied: [0; N],
            ts_ns,
        };
        bus.publish();
        Ok(bus)
    }

    /// Gives every drive the distributed clock `dc` (by default: supported, not required, the
    /// control period).
    pub fn set_dc(&mut self, dc: DcConfig) {
        for e in self.escs.iter_mut() {
            e.set_dc(dc);
        }
    }

    /// One line per drive: its AL state and SYNC0 as configured (`pkm-vdrives` prints them
    /// when it stops).
    pub fn dc_lines(&self) -> Vec<String> {
        self.escs
            .iter()
            .enumerate()
            .map(|(k, e)| {
                let dc = e.dc();
                let s = e.sync0();
                let al = match e.al_state() {
                    esc::AL_INIT => "INIT",
                    esc::AL_PREOP => "PRE-OP",
                    esc::AL_SAFEOP => "SAFE-OP",
                    esc::AL_OP => "OP",
                    _ => "BOOT",
                };
                let sync = if !dc.supported {
                    "no distributed clock".to_string()
                } else if s.active {
                    format!(
                        "SYNC0 active, cycle {} ns (the drive's period {} ns), system time difference {} ns",
                        s.cycle_ns,
                        dc.period_ns,
                        e.system_time_difference()
                    )
                } else {
                    format!("SYNC0 not active (the drive's period {} ns)", dc.period_ns)
                };
                format!("SubDevice {k}: {al} (AL status code {:#06x}), {sync}", e.al_code())
            })
            .collect()
    }

    /// The last measurement of the simulated robot.
    pub fn state(&self) -> Option<JointState<N>> {
        self.last.map(|m| m.state)
    }

    /// Writes every drive's inputs from the plant's last measurement.
    fn publish(&mut self) {
        let Some(m) = self.last else { return };
        for (i, e) in self.escs.iter_mut().enumerate() {
            let a = &self.axes[i];
            let inputs = Inputs {
                statusword: e.statusword(),
                position: a.rad_to_counts(m.state.q[i]),
                velocity: a.rad_per_s_to_counts_per_s(m.state.qd[i]),
                torque: self.applied[i],
            };
            e.set_inputs(&inputs);
        }
    }

    /// Processes one Ethernet frame in place (every EtherCAT datagram through every drive, in
    /// ring order), then advances the plant if the frame carried process data to enabled
    /// drives. Returns `None` for a frame that is not an EtherCAT frame from a master.
    pub fn process(&mut self, frame: &mut [u8]) -> Option<FrameOutcome> {
        if frame.len() < 16 || frame[12] != 0x88 || frame[13] != 0xA4 || frame[6] & 0x02 != 0 {
            return None;
        }
        // the first SubDevice marks the frame as processed (the source MAC's U/L bit)
        frame[6] |= 0x02;
        let hdr = u16::from_le_bytes([frame[14], frame[15]]);
        if hdr >> 12 != 1 {
            return None;
        }
        let total = (hdr & 0x07FF) as usize;
        let body_end = (16 + total).min(frame.len());
        let enabled_before = self.all_enabled();
        self.frames += 1;
        let t = self.frames * self.ts_ns.max(1);
        let mut at = 16;
        while at + 12 <= body_end {
            let cmd = frame[at];
            let mut adp = u16::from_le_bytes([frame[at + 2], frame[at + 3]]);
            let ado = u16::from_le_bytes([frame[at + 4], frame[at + 5]]);
            let logical = u32::from_le_bytes([frame[at + 2], frame[at + 3], frame[at + 4], frame[at + 5]]);
            let lf = u16::from_le_bytes([frame[at + 6], frame[at + 7]]);
            let len = (lf & 0x07FF) as usize;
            let more = lf & 0x8000 != 0;
            let d0 = at + 10;
            if d0 + len + 2 > body_end {
                break;
            }
            let mut wkc = u16::from_le_bytes([frame[d0 + len], frame[d0 + len + 1]]);
            for e in self.escs.iter_mut() {
                e.local_time = t;
                e.datagram(cmd, &mut adp, ado, logical, &mut frame[d0..d0 + len], &mut wkc);
            }
            if (1..=3).contains(&cmd) || cmd == 13 {
                frame[at + 2..at + 4].copy_from_slice(&adp.to_le_bytes());
            }
            frame[d0 + len..d0 + len + 2].copy_from_slice(&wkc.to_le_bytes());
            at = d0 + len + 2;
            if !more {
                break;
            }
        }
        let pd = !self.escs.is_empty() && self.escs.iter().all(|e| e.pd_written);
        let mut out = FrameOutcome::default();
        if enabled_before && pd && self.escs.len() == N {
            let mut torque = pkm_model::Vector::<N>::zeros();
            for i in 0..N {
                let (_, target) = self.escs[i].outputs();
                let lim = self.escs[i].max_torque() as i16;
                let p = target.clamp(-lim, lim);
                self.applied[i] = p;
                torque[i] = self.axes[i].permille_to_torque(p);
            }
            let cmd = Command {
                cycle: self.step,
                torque,
                ack_tick: self.step,
                safe: false,
            };
            match self.plant.write(&cmd).and_then(|_| self.plant.read(self.step + 1)) {
                Ok(m) => {
                    self.step += 1;
                    if let Some(m) = m {
                        self.last = Some(m);
                    }
                }
                Err(_) => {
                    // the simulated robot failed: every drive faults (0x5000: device hardware)
                    for e in self.escs.iter_mut() {
                        e.raise_fault(0x5000);
                    }
                }
            }
            out.advanced = true;
        } else {
            self.applied = [0; N];
        }
        for e in self.escs.iter_mut() {
            e.after_frame();
        }
        // faults due at this step
        for f in self.faults.iter() {
            match *f {
                Fault::Drive { at, axis, code } if at == self.step && out.advanced => {
                    if let Some(e) = self.escs.get_mut(axis) {
                        e.raise_fault(code);
                    }
                }
                Fault::SafeOp { at, axis } if at == self.step && out.advanced => {
                    if let Some(e) = self.escs.get_mut(axis) {
                        e.force_al(esc::AL_SAFEOP, 0x001B);
                    }
                }
                Fault::Wkc { at, axis } if at == self.step && out.advanced => {
                    if let Some(e) = self.escs.get_mut(axis) {
                        e.drop_wkc = true;
                    }
                }
                Fault::LinkDown { at } if at == self.step && out.advanced => out.link_down = true,
                _ => {}
            }
        }
        self.publish();
        Some(out)
    }

    /// The sync-manager watchdogs at `now` ([`Esc::check_watchdog`]): each SubDevice whose
    /// watchdog expired now, with how long it went without process data, written into
    /// `expired` (cleared first).
    pub fn check_watchdogs(&mut self, now: std::time::Instant, expired: &mut Vec<(usize, std::time::Duration)>) {
        expired.clear();
        for (k, e) in self.escs.iter_mut().enumerate() {
            if let Some(quiet) = e.check_watchdog(now) {
                expired.push((k, quiet));
            }
        }
        if !expired.is_empty() {
            self.applied = [0; N];
            self.publish();
        }
    }

    fn all_enabled(&self) -> bool {
        !self.escs.is_empty()
            && self
                .escs
                .iter()
                .all(|e| e.al_state() == esc::AL_OP && e.drive == State::OperationEnabled)
    }
}

/// What a serve loop did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServeSummary {
    /// Frames answered.
    pub frames: u64,
    /// Plant steps.
    pub steps: u64,
    /// The link was taken down by an injected fault.
    pub link_down: bool,
}

/// Answers frames on `iface` until `idle` passes without one (after the first), `max_steps`
/// plant steps were taken, or a link-down fault took the interface down.
pub fn serve<const N: usize>(
    bus: &mut VirtualBus<N>,
    iface: &str,
    idle: std::time::Duration,
    max_steps: u64,
) -> Result<ServeSummary, String> {
    let sock = RawSocket::open(iface).map_err(|e| format!("{iface}: cannot open a raw EtherCAT socket: {e}"))?;
    // short: the sync-manager watchdogs are checked between frames
    sock.set_timeout(std::time::Duration::from_millis(2))
        .map_err(|e| format!("{iface}: {e}"))?;
    eprintln!("pkm-vdrives: listening on {iface}");
    let mut buf = vec![0u8; 2048];
    let mut last_frame = std::time::Instant::now();
    let mut summary = ServeSummary::default();
    let mut expired = Vec::with_capacity(bus.escs.len());
    loop {
        match sock.recv(&mut buf) {
            Ok(Some(n)) => {
                if let Some(out) = bus.process(&mut buf[..n]) {
                    if out.link_down {
                        summary.link_down = true;
                        set_link_down(iface)?;
                        break;
                    }
                    sock.send(&buf[..n]).map_err(|e| format!("{iface}: send: {e}"))?;
                    summary.frames += 1;
                    last_frame = std::time::Instant::now();
                }
            }
            Ok(None) => {}
            Err(e) => return Err(format!("{iface}: receive: {e}")),
        }
        bus.check_watchdogs(std::time::Instant::now(), &mut expired);
        for &(k, quiet) in &expired {
            let e = &bus.escs[k];
            eprintln!(
                "pkm-vdrives: SubDevice {k}: sync-manager watchdog expired after {:.1} ms without process data (watchdog {:.1} ms): {} (AL status code {:#06x}), {}, torque {}",
                quiet.as_secs_f64() * 1e3,
                e.watchdog_time().unwrap_or_default().as_secs_f64() * 1e3,
                if e.al_state() == esc::AL_SAFEOP { "SAFE-OP" } else { "not SAFE-OP" },
                e.al_code(),
                e.drive.name(),
                bus.applied[k]
            );
        }
        if bus.step >= max_steps || last_frame.elapsed() > idle {
            break;
        }
    }
    summary.steps = bus.step;
    Ok(summary)
}

fn set_link_down(iface: &str) -> Result<(), String> {
    let st = std::process::Command::new("ip")
        .args(["link", "set", "dev", iface, "down"])
        .status()
        .map_err(|e| format!("ip link set {iface} down: {e}"))?;
    if st.success() {
        Ok(())
    } else {
        Err(format!("ip link set {iface} down failed"))
    }
}
