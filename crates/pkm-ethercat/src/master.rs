//! The EtherCAT master side: the bus brought up with ethercrab, the drives configured at
//! PRE-OP for cyclic synchronous torque, and [`EthercatRobot`], a
//! [`pkm_rt::RobotInterface`] doing one process-data exchange per cycle.

use std::time::{Duration, Instant};

use ethercrab::subdevice_group::{CycleInfo, PreOp};
use ethercrab::{DcSupport, MainDevice, MainDeviceConfig, PduStorage, SubDeviceState, Timeouts};
use futures_lite::future::block_on;
use pkm_control::JointState;
use pkm_model::Vector;
use pkm_rt::{BusFault, Command, Measurement, RobotError, RobotInterface};

use crate::cia402::{self, controlword_toward, Goal, State};
use crate::dc::{self, Group, OpGroup, UpError, MAX_PDI, MAX_SUBDEVICES};
use crate::hw::{DcMode, Hardware, HwError, SubDeviceAddr};
use crate::sdo::{self, Inputs, Value};

const MAX_FRAMES: usize = 16;
const MAX_PDU_DATA: usize = PduStorage::element_size(1100);

/// ESC register: the watchdog divider ((value + 2) × 40 ns per watchdog unit).
const WATCHDOG_DIVIDER: u16 = 0x0400;
/// ESC register: the process data (sync manager 2) watchdog time, in watchdog units.
const WATCHDOG_TIME_PD: u16 = 0x0420;

/// A failure to bring the bus up (before anything is enabled).
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The hardware file does not match the bus (a missing SubDevice, a wrong identity): a
    /// located error.
    #[error(transparent)]
    Hw(#[from] HwError),
    /// The interface could not be opened (permissions: CAP_NET_RAW).
    #[error("cannot open the interface: {0} (raw sockets need root or CAP_NET_RAW)")]
    Open(std::io::Error),
    /// A drive refused a state (its AL status code): before OP, nothing enabled.
    #[error("{axis}: refused {state}: AL status code {code:#06x} ({})", dc::al_code_words(*code))]
    Refused {
        /// The axis (or the SubDevice, when no axis has it).
        axis: String,
        /// The state requested.
        state: &'static str,
        /// The AL status code.
        code: u16,
    },
    /// A loop period SYNC0 cannot have.
    #[error("the loop's period {0:?}: allowed 1 µs to 4.29 s (SYNC0's cycle is 32-bit ns)")]
    Period(Duration),
    /// An EtherCAT step failed.
    #[error("{step}: {error}")]
    Ethercat {
        /// What was being done.
        step: String,
        /// ethercrab's error.
        error: ethercrab::error::Error,
    },
}

fn ecat(step: impl Into<String>) -> impl FnOnce(ethercrab::error::Error) -> BusError {
    let step = step.into();
    move |error| BusError::Ethercat { step, error }
}

/// `ethercat://IFACE` → `IFACE`.
pub fn parse_plant(plant: &str) -> Result<&str, String> {
    match plant.strip_prefix("ethercat://") {
        Some(i) if !i.is_empty() && i.len() < 16 && i.bytes().all(|b| b.is_ascii_graphic() && b != b'/') => Ok(i),
        _ => Err(format!(
            "--plant {plant}: allowed `ethercat://IFACE` (a network interface name)"
        )),
    }
}

/// A timeout in seconds from an option, checked.
pub fn timeout_from_s(option: &str, s: f64) -> Result<Duration, String> {
    if s.is_finite() && s > 0.0 && s <= 600.0 {
        Ok(Duration::from_secs_f64(s))
    } else {
        Err(format!("{option} {s}: allowed 0 < S ≤ 600"))
    }
}

/// The bus, up to PRE-OP, with every axis matched to its SubDevice.
struct Bus {
    md: &'static MainDevice<'static>,
    group: Group<PreOp>,
    /// Group index of each axis' SubDevice.
    map: Vec<usize>,
    /// Each SubDevice's distributed clock (group order).
    dc: Vec<DcSupport>,
}

fn timeouts() -> Timeouts {
    Timeouts {
        // generous: a busy machine must not turn into lost frames at start-up
        pdu: Duration::from_millis(100),
        state_transition: Duration::from_secs(10),
        mailbox_response: Duration::from_secs(2),
        mailbox_echo: Duration::from_millis(500),
        eeprom: Duration::from_millis(100),
        ..Timeouts::default()
    }
}

/// Opens the interface, finds the SubDevices (to PRE-OP) and matches them to the hardware
/// description's axes (position or alias, then identity): a mismatch is the file's located
/// error, before anything is configured.
fn connect(iface: &str, hw: &Hardware, pdu_timeout: Duration) -> Result<Bus, BusError> {
    // one storage per bus, for the life of the process
    let storage: &'static PduStorage<MAX_FRAMES, MAX_PDU_DATA> = Box::leak(Box::new(PduStorage::new()));
    let (tx, rx, pdu_loop) = storage.try_split().map_err(|_| BusError::Ethercat {
        step: "PDU storage".into(),
        error: ethercrab::error::Error::Internal,
    })?;
    let t = Timeouts {
        pdu: pdu_timeout,
        ..timeouts()
    };
    let md: &'static MainDevice<'static> = Box::leak(Box::new(MainDevice::new(
        pdu_loop,
        t,
        MainDeviceConfig {
            dc_static_sync_iterations: 0,
            // a frame lost at start-up is sent again (the cyclic exchange counts its losses)
            retry_behaviour: ethercrab::RetryBehaviour::Count(2),
        },
    )));
    let transport = crate::txrx::Transport::open(iface, tx, rx).map_err(BusError::Open)?;
    std::thread::Builder::new()
        .name("ethercat-txrx".into())
        .spawn(move || transport.run())
        .map_err(BusError::Open)?;
    let group = block_on(md.init_single_group::<MAX_SUBDEVICES, MAX_PDI>(crate::clock::now_ns))
        .map_err(ecat("finding the SubDevices"))?;
    let found: Vec<(u16, u32, u32, String, DcSupport)> = group
        .iter(md)
        .map(|s| {
            let id = s.identity();
            (
                s.alias_address(),
                id.vendor_id,
                id.product_id,
                s.name().to_string(),
                s.dc_support(),
            )
        })
        .collect();
    let mut map = Vec::with_capacity(hw.axes.len());
    for (i, a) in hw.axes.iter().enumerate() {
        let idx = match a.subdevice {
            SubDeviceAddr::Position(p) => (usize::from(p) < found.len()).then_some(usize::from(p)),
            SubDeviceAddr::Alias(al) => found.iter().position(|f| f.0 == al),
        };
        let Some(idx) = idx else {
            let (key, v) = match a.subdevice {
                SubDeviceAddr::Position(p) => ("position", format!("{p}")),
                SubDeviceAddr::Alias(al) => ("alias", format!("{al:#06x}")),
            };
            let aliases: Vec<String> = found.iter().map(|f| format!("{:#06x}", f.0)).collect();
            return Err(hw
                .axis_error(
                    i,
                    key,
                    v,
                    &format!(
                        "a SubDevice on the bus: {} found (positions 0 to {}, aliases {})",
                        found.len(),
                        found.len().saturating_sub(1),
                        if aliases.is_empty() {
                            "none".into()
                        } else {
                            aliases.join(", ")
                        }
                    ),
                )
                .into());
        };
        let (_, vendor, product, ref name, _) = found[idx];
        if vendor != a.vendor {
            return Err(hw
                .axis_error(
                    i,
                    "vendor",
                    format!("{:#010x}", a.vendor),
                    &format!("the SubDevice's vendor {vendor:#010x} ({name})"),
                )
                .into());
        }
        if product != a.product {
            return Err(hw
                .axis_error(
                    i,
                    "product",
                    format!("{:#010x}", a.product),
                    &format!("the SubDevice's product {product:#010x} ({name})"),
                )
                .into());
        }
        map.push(idx);
    }
    let dc = found.iter().map(|f| f.4).collect();
    Ok(Bus { md, group, map, dc })
}

fn al_name(s: SubDeviceState) -> &'static str {
    match s {
        SubDeviceState::Init => "INIT",
        SubDeviceState::PreOp => "PRE-OP",
        SubDeviceState::SafeOp => "SAFE-OP",
        SubDeviceState::Op => "OP",
        SubDeviceState::Bootstrap => "BOOT",
        _ => "unknown",
    }
}

/// With `bus.dc = "sync0"`, every axis' SubDevice must have SYNC0: the file's located error
/// otherwise, before anything is configured.
fn check_sync0(bus: &Bus, hw: &Hardware) -> Result<(), BusError> {
    if hw.dc != DcMode::Sync0 {
        return Ok(());
    }
    for (a, &idx) in hw.axes.iter().zip(&bus.map) {
        if !dc::has_sync0(bus.dc[idx]) {
            let name = bus
                .group
                .subdevice(bus.md, idx)
                .map(|s| s.name().to_string())
                .unwrap_or_default();
            return Err(hw
                .bus_error(
                    "dc",
                    "\"sync0\"",
                    &format!(
                        "drives with SYNC0, axis {} is on SubDevice {idx} ({name}): {}; \"off\" runs the drives sync-manager-synchronous",
                        a.name,
                        dc::support_words(bus.dc[idx])
                    ),
                )
                .into());
        }
    }
    Ok(())
}

/// `pkm hw status`: the SubDevices found, their identity, AL state, CiA 402 state, error code
/// and joint angle, read by SDO at PRE-OP (nothing is enabled).
pub fn status(iface: &str, hw: &Hardware, timeout: Duration) -> Result<Vec<String>, BusError> {
    let bus = connect(iface, hw, timeout.min(Duration::from_secs(1)))?;
    let mut lines = vec![format!("{iface}: {} SubDevices", bus.group.len())];
    for (k, s) in bus.group.iter(bus.md).enumerate() {
        let id = s.identity();
        let axis = bus.map.iter().position(|&m| m == k);
        let (al, code) = block_on(s.status()).map_err(ecat(format!("SubDevice {k}: AL status")))?;
        let mut l = format!(
            "  {k}: {} vendor {:#010x} product {:#010x} revision {} serial {} alias {:#06x}, {} (AL status code {:#06x}), {}",
            s.name(),
            id.vendor_id,
            id.product_id,
            id.revision,
            id.serial,
            s.alias_address(),
            al_name(al),
            u16::from(code),
            dc::support_words(bus.dc[k])
        );
        if let Some(i) = axis {
            let a = &hw.axes[i];
            let sw: u16 =
                block_on(s.sdo_read(sdo::STATUSWORD, 0)).map_err(ecat(format!("{}: reading 0x6041", a.name)))?;
            let pos: i32 =
                block_on(s.sdo_read(sdo::POSITION_ACTUAL, 0)).map_err(ecat(format!("{}: reading 0x6064", a.name)))?;
            let err: u16 = block_on(s.sdo_read(sdo::ERROR_CODE, 0)).unwrap_or(0);
            let st = State::from_statusword(sw)
                .map(|s| s.name())
                .unwrap_or("undefined statusword");
            l.push_str(&format!(
                "; axis {}: {st} (statusword {sw:#06x}), q = {:.6} rad ({pos} counts)",
                a.name,
                a.counts_to_rad(pos)
            ));
            if err != 0 {
                l.push_str(&format!(", error {err:#06x} ({})", cia402::error_code_words(err)));
            }
        } else {
            l.push_str("; not in the hardware file");
        }
        lines.push(l);
    }
    Ok(lines)
}

/// The robot over EtherCAT: one process-data exchange per cycle.
pub struct EthercatRobot<const N: usize> {
    md: &'static MainDevice<'static>,
    group: OpGroup,
    states: [SubDeviceState; MAX_SUBDEVICES],
    cycle_info: Option<CycleInfo>,
    map: [usize; N],
    hw: Hardware,
    names: [&'static str; N],
    iface: String,
    expected_wkc: u16,
    lost_in_a_row: u32,
    last_cw: [u16; N],
    goal: Goal,
    pending: Option<Measurement<N>>,
    tick: u64,
    last: Measurement<N>,
}

impl<const N: usize> EthercatRobot<N> {
    /// Brings the bus up: finds the SubDevices, checks them against the hardware file,
    /// configures every drive at PRE-OP over CoE (cyclic synchronous torque, torque limit,
    /// rated torque, the process data mapping) and its sync-manager watchdog (the file's
    /// `bus.watchdog_ms`: a drive that receives no process data for that long leaves OP and
    /// takes the power off its motor by itself), and takes them to OP. With `bus.dc =
    /// "sync0"` (the default), SYNC0 is selected on every axis' drive at PRE-OP with
    /// `period`, the loop's period, and every exchange distributes the system time. A drive
    /// that refuses SAFE-OP or OP is named with its AL status code. Nothing is enabled.
    pub fn open(iface: &str, hw: &Hardware, period: Duration) -> Result<Self, BusError> {
        hw.check_joints(N)?;
        if period < Duration::from_micros(1) || period.as_nanos() > u128::from(u32::MAX) {
            return Err(BusError::Period(period));
        }
        let bus = connect(iface, hw, Duration::from_millis(100))?;
        check_sync0(&bus, hw)?;
        for (i, a) in hw.axes.iter().enumerate() {
            let s = bus.group.subdevice(bus.md, bus.map[i]).map_err(ecat(a.name.clone()))?;
            for (index, sub, v) in sdo::pre_op_writes(a) {
                let step = format!("{}: writing {index:#06x}:{sub}", a.name);
                match v {
                    Value::U8(x) => block_on(s.sdo_write(index, sub, x)),
                    Value::U16(x) => block_on(s.sdo_write(index, sub, x)),
                    Value::U32(x) => block_on(s.sdo_write(index, sub, x)),
                }
                .map_err(ecat(step))?;
            }
            // the sync-manager watchdog: divider 2498 (100 µs units), then the time
            let units = (hw.watchdog_ms.clamp(1, crate::hw::MAX_WATCHDOG_MS as u32) * 10) as u16;
            block_on(s.register_write(WATCHDOG_DIVIDER, 2498u16))
                .map_err(ecat(format!("{}: writing the watchdog divider 0x0400", a.name)))?;
            block_on(s.register_write(WATCHDOG_TIME_PD, units))
                .map_err(ecat(format!("{}: writing the process data watchdog 0x0420", a.name)))?;
        }
        let sync0 = (hw.dc == DcMode::Sync0).then_some(period);
        let group =
            dc::to_op(bus.md, bus.group, &bus.map, sync0, timeouts().state_transition).map_err(|e| match e {
                UpError::Ethercat(step, error) => BusError::Ethercat { step, error },
                UpError::Refused { sub, state, code } => BusError::Refused {
                    axis: match bus.map.iter().position(|&m| m == sub) {
                        Some(i) => hw.axes[i].name.clone(),
                        None => format!("SubDevice {sub}"),
                    },
                    state,
                    code,
                },
            })?;
        let mut map = [0usize; N];
        map.copy_from_slice(&bus.map);
        let names: [&'static str; N] = std::array::from_fn(|i| &*Box::leak(hw.axes[i].name.clone().into_boxed_str()));
        let expected_wkc = 3 * group.len() as u16;
        Ok(Self {
            md: bus.md,
            group,
            states: [SubDeviceState::Op; MAX_SUBDEVICES],
            cycle_info: None,
            map,
            hw: hw.clone(),
            names,
            iface: iface.into(),
            expected_wkc,
            lost_in_a_row: 0,
            last_cw: [0; N],
            goal: Goal::Disabled,
            pending: None,
            tick: 0,
            last: Measurement::new(
                JointState {
                    q: Vector::<N>::zeros(),
                    qd: Vector::<N>::zeros(),
                },
                0,
            ),
        })
    }

    /// One exchange: controlwords toward the goal and the torques, then the inputs.
    /// `Ok(None)`: the frame was lost (within the budget).
    fn exchange(&mut self, torque: &Vector<N>) -> Result<Option<[Inputs; N]>, RobotError> {
        for i in 0..N {
            let s = self
                .group
                .subdevice(self.md, self.map[i])
                .map_err(|_| self.link_err())?;
            let sw = Inputs::unpack(&s.inputs_raw()).statusword;
            let state = State::from_statusword(sw);
            let cw = controlword_toward(state, self.goal, self.last_cw[i]);
            let p = if state == Some(State::OperationEnabled) && self.goal == Goal::Enabled {
                self.hw.axes[i].torque_to_permille(torque[i])
            } else {
                0
            };
            sdo::pack_outputs(&mut s.outputs_raw_mut(), cw, p);
            self.last_cw[i] = cw;
        }
        let r = self.group.exchange(self.md, &mut self.states);
        let (wkc, cycle) = match r {
            Ok(r) => r,
            Err(ethercrab::error::Error::Timeout(_)) => {
                self.lost_in_a_row += 1;
                if self.lost_in_a_row > self.hw.lost_frames {
                    return Err(RobotError::Bus {
                        axis: None,
                        fault: BusFault::FramesLost {
                            lost: self.lost_in_a_row,
                            budget: self.hw.lost_frames,
                        },
                    });
                }
                return Ok(None);
            }
            Err(_) => return Err(self.link_err()),
        };
        self.lost_in_a_row = 0;
        self.cycle_info = cycle.or(self.cycle_info);
        // a SubDevice that left OP, then the working counter
        for i in 0..N {
            if let Some(&st) = self.states.get(self.map[i]) {
                if st != SubDeviceState::Op {
                    let code = self
                        .group
                        .subdevice(self.md, self.map[i])
                        .ok()
                        .and_then(|s| block_on(s.register_read::<u16>(0x0134u16)).ok())
                        .unwrap_or(0);
                    return Err(RobotError::Bus {
                        axis: Some(self.names[i]),
                        fault: BusFault::LeftOp {
                            state: al_name(st),
                            al_code: code,
                        },
                    });
                }
            }
        }
        if wkc != self.expected_wkc {
            return Err(RobotError::Bus {
                axis: None,
                fault: BusFault::WorkingCounter {
                    got: wkc,
                    expected: self.expected_wkc,
                },
            });
        }
        let mut out = [Inputs::default(); N];
        for i in 0..N {
            let s = self
                .group
                .subdevice(self.md, self.map[i])
                .map_err(|_| self.link_err())?;
            out[i] = Inputs::unpack(&s.inputs_raw());
        }
        Ok(Some(out))
    }

    /// The distributed clock's information of the last exchange (system time, offset into
    /// the SYNC0 cycle), with SYNC0.
    pub fn cycle_info(&self) -> Option<CycleInfo> {
        self.cycle_info
    }

    /// Each axis' SYNC0 as its drive has it, read back (0x0981, 0x09A0): activated (cyclic
    /// operation and SYNC0) and its cycle (ns).
    pub fn sync0(&self) -> Result<[(bool, u32); N], BusError> {
        let mut out = [(false, 0); N];
        for (i, o) in out.iter_mut().enumerate() {
            let s = self
                .group
                .subdevice(self.md, self.map[i])
                .map_err(ecat(self.names[i]))?;
            *o = dc::sync0_of(&s).map_err(ecat(format!("{}: reading 0x0981 / 0x09A0", self.names[i])))?;
        }
        Ok(out)
    }

    fn link_err(&self) -> RobotError {
        RobotError::Link {
            op: pkm_rt::LinkOp::Receive,
            kind: std::io::ErrorKind::Other,
            os_code: None,
        }
    }

    fn drive_fault(&self, i: usize) -> RobotError {
        let code: u16 = self
            .group
            .subdevice(self.md, self.map[i])
            .ok()
            .and_then(|s| block_on(s.sdo_read(sdo::ERROR_CODE, 0)).ok())
            .unwrap_or(0);
        RobotError::Bus {
            axis: Some(self.names[i]),
            fault: BusFault::DriveFault {
                code,
                words: cia402::error_code_words(code),
            },
        }
    }

    fn measurement(&mut self, inputs: &[Inputs; N]) -> Measurement<N> {
        let mut q = Vector::<N>::zeros();
        let mut qd = Vector::<N>::zeros();
        for i in 0..N {
            let a = &self.hw.axes[i];
            q[i] = a.counts_to_rad(inputs[i].position);
            qd[i] = a.counts_per_s_to_rad_per_s(inputs[i].velocity);
        }
        self.tick += 1;
        Measurement::new(JointState { q, qd }, self.tick)
    }

    /// Runs exchanges toward `goal` until every drive is in one of `done` (or `limit` passes).
    fn drive_to(&mut self, goal: Goal, done: &[State], limit: Duration) -> Result<Option<[Inputs; N]>, RobotError> {
        self.goal = goal;
        let t0 = Instant::now();
        let zero = Vector::<N>::zeros();
        let mut faults_seen = [0u32; N];
        loop {
            if let Some(inp) = self.exchange(&zero)? {
                let states: [Option<State>; N] = std::array::from_fn(|i| State::from_statusword(inp[i].statusword));
                if states.iter().all(|s| s.is_some_and(|s| done.contains(&s))) {
                    return Ok(Some(inp));
                }
                for i in 0..N {
                    if states[i] == Some(State::Fault) && goal == Goal::Enabled {
                        faults_seen[i] += 1;
                        // a fault that two resets did not clear
                        if faults_seen[i] > 6 {
                            return Err(self.drive_fault(i));
                        }
                    }
                }
            }
            if t0.elapsed() > limit {
                return Ok(None);
            }
        }
    }
}

impl<const N: usize> RobotInterface<N> for EthercatRobot<N> {
    fn describe(&self) -> String {
        format!(
            "ethercat://{} ({} CiA 402 drives, cyclic synchronous torque, {})",
            self.iface,
            N,
            match &self.group {
                OpGroup::Dc(_) => "SYNC0",
                OpGroup::Free(_) => "sync-manager-synchronous",
            }
        )
    }

    /// The enable sequence (fault reset, shutdown, switch on, enable operation) with zero
    /// torque; the first measurement once every drive is in operation enabled.
    fn start(&mut self, timeout: Duration) -> Result<Measurement<N>, RobotError> {
        match self.drive_to(Goal::Enabled, &[State::OperationEnabled], timeout)? {
            Some(inp) => {
                let m = self.measurement(&inp);
                self.last = m;
                Ok(m)
            }
            None => {
                // name the drive that did not enable
                let inp: [Inputs; N] = std::array::from_fn(|i| {
                    self.group
                        .subdevice(self.md, self.map[i])
                        .map(|s| Inputs::unpack(&s.inputs_raw()))
                        .unwrap_or_default()
                });
                for i in 0..N {
                    match State::from_statusword(inp[i].statusword) {
                        Some(State::OperationEnabled) => {}
                        Some(State::Fault) => return Err(self.drive_fault(i)),
                        s => {
                            return Err(RobotError::Bus {
                                axis: Some(self.names[i]),
                                fault: BusFault::Disabled {
                                    state: s.map(|s| s.name()).unwrap_or("undefined statusword"),
                                },
                            })
                        }
                    }
                }
                Err(RobotError::NoAnswer {
                    waited_ms: timeout.as_millis() as u64,
                    rejected: 0,
                    joints: N,
                })
            }
        }
    }

    #[inline]
    fn read(&mut self, _cycle: u64) -> Result<Option<Measurement<N>>, RobotError> {
        Ok(self.pending.take())
    }

    #[inline]
    fn write(&mut self, cmd: &Command<N>) -> Result<(), RobotError> {
        self.goal = Goal::Enabled;
        let Some(inp) = self.exchange(&cmd.torque)? else {
            return Ok(());
        };
        for i in 0..N {
            match State::from_statusword(inp[i].statusword) {
                Some(State::OperationEnabled) => {}
                Some(State::Fault | State::FaultReactionActive) => return Err(self.drive_fault(i)),
                s => {
                    return Err(RobotError::Bus {
                        axis: Some(self.names[i]),
                        fault: BusFault::Disabled {
                            state: s.map(|s| s.name()).unwrap_or("undefined statusword"),
                        },
                    })
                }
            }
        }
        let m = self.measurement(&inp);
        self.last = m;
        self.pending = Some(m);
        Ok(())
    }

    /// Quick stop, then disable voltage (bounded: 1 s each).
    fn stop(&mut self, _cmd: &Command<N>) -> Result<(), RobotError> {
        self.pending = None;
        let qs = self.drive_to(
            Goal::QuickStop,
            &[State::QuickStopActive, State::SwitchOnDisabled, State::Fault],
            Duration::from_secs(1),
        );
        let off = self.drive_to(
            Goal::Disabled,
            &[State::SwitchOnDisabled, State::Fault],
            Duration::from_secs(1),
        );
        qs.and(off).map(|_| ())
    }
}
