//! Distributed clocks and the way to OP: SYNC0 selected on the drives at PRE-OP and
//! configured with the loop's period (ethercrab's DC configuration), SAFE-OP requested and
//! watched so that a drive refusing it is named with its AL status code at once, then OP, and
//! the group that exchanges process data with (`"sync0"`) or without (`"off"`) the system
//! time distribution.

use std::time::{Duration, Instant};

use ethercrab::subdevice_group::{CycleInfo, DcConfiguration, HasDc, NoDc, Op, PreOp};
use ethercrab::{DcSupport, DcSync, MainDevice, SubDevice, SubDeviceGroup, SubDevicePdi, SubDeviceRef, SubDeviceState};
use futures_lite::future::block_on;

/// The most SubDevices on the bus.
pub const MAX_SUBDEVICES: usize = 16;
/// The process data image's size (bytes).
pub const MAX_PDI: usize = 512;

/// ESC register: AL control.
pub const AL_CONTROL: u16 = 0x0120;
/// ESC register: AL status (the state, bit 4 the error flag).
pub const AL_STATUS: u16 = 0x0130;
/// ESC register: AL status code.
pub const AL_STATUS_CODE: u16 = 0x0134;
/// ESC register: DC activation (bit 0 cyclic operation, bit 1 SYNC0).
pub const DC_ACTIVATION: u16 = 0x0981;
/// ESC register: SYNC0 cycle time (ns).
pub const DC_SYNC0_CYCLE: u16 = 0x09A0;

/// When SYNC0 starts after its configuration (system time).
pub const SYNC0_START_DELAY: Duration = Duration::from_millis(100);

/// A SubDevice of a group with its process data.
pub type PdiRef<'m, 'g> = SubDeviceRef<'m, SubDevicePdi<'g, MAX_PDI, ethercrab::DefaultLock>>;

/// A group of SubDevices in state `S`, with (`HasDc`) or without distributed clocks.
pub type Group<S, D = NoDc> = SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, ethercrab::DefaultLock, S, D>;

/// The group in OP: exchanging with the system time distribution (SYNC0) or without.
pub enum OpGroup {
    /// `bus.dc = "off"`.
    Free(Group<Op>),
    /// `bus.dc = "sync0"`.
    Dc(Group<Op, HasDc>),
}

impl OpGroup {
    /// SubDevice `i` of the group.
    pub fn subdevice<'m, 'g>(
        &'g self,
        md: &'m MainDevice<'m>,
        i: usize,
    ) -> Result<PdiRef<'m, 'g>, ethercrab::error::Error> {
        match self {
            OpGroup::Free(g) => g.subdevice(md, i),
            OpGroup::Dc(g) => g.subdevice(md, i),
        }
    }

    /// The number of SubDevices.
    pub fn len(&self) -> usize {
        match self {
            OpGroup::Free(g) => g.len(),
            OpGroup::Dc(g) => g.len(),
        }
    }

    /// The group has no SubDevices.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// One process-data exchange (one frame: the system time's FRMW with SYNC0, the LRW, the
    /// AL states): the working counter and, with SYNC0, the distributed clock's cycle
    /// information; each SubDevice's AL state written into `states` (group order).
    /// Allocation-free.
    pub fn exchange<'m>(
        &self,
        md: &'m MainDevice<'m>,
        states: &mut [SubDeviceState; MAX_SUBDEVICES],
    ) -> Result<(u16, Option<CycleInfo>), ethercrab::error::Error> {
        fn copy(to: &mut [SubDeviceState; MAX_SUBDEVICES], from: &[SubDeviceState]) {
            for (k, t) in to.iter_mut().enumerate() {
                *t = from.get(k).copied().unwrap_or(SubDeviceState::Op);
            }
        }
        match self {
            OpGroup::Free(g) => {
                let r = block_on(g.tx_rx(md))?;
                copy(states, &r.subdevice_states);
                Ok((r.working_counter, None))
            }
            OpGroup::Dc(g) => {
                let r = block_on(g.tx_rx_dc(md))?;
                copy(states, &r.subdevice_states);
                Ok((r.working_counter, Some(r.extra)))
            }
        }
    }
}

/// Why the way to OP failed.
#[derive(Debug)]
pub enum UpError {
    /// An EtherCAT step failed.
    Ethercat(String, ethercrab::error::Error),
    /// SubDevice `sub` (group index) refused `state` with `code` (its AL status code).
    Refused {
        /// Group index.
        sub: usize,
        /// The state requested.
        state: &'static str,
        /// The AL status code.
        code: u16,
    },
}

fn step(s: &str) -> impl FnOnce(ethercrab::error::Error) -> UpError + '_ {
    move |e| UpError::Ethercat(s.into(), e)
}

/// Whether a SubDevice can run SYNC0 (a distributed clock with sync units, 32 or 64 bit).
pub fn has_sync0(d: DcSupport) -> bool {
    matches!(d, DcSupport::Bits32 | DcSupport::Bits64)
}

/// The distributed clock in words (`pkm hw status`).
pub fn support_words(d: DcSupport) -> &'static str {
    match d {
        DcSupport::None => "no distributed clock",
        DcSupport::RefOnly => "distributed clock without SYNC units",
        DcSupport::Bits32 => "distributed clock (32 bit), SYNC0",
        DcSupport::Bits64 => "distributed clock (64 bit), SYNC0",
    }
}

/// Requests SAFE-OP on every SubDevice and waits (up to `limit`) until all are there; the
/// first that refuses it (its error flag set) is returned with its AL status code.
fn safe_op<S: std::ops::Deref<Target = SubDevice>>(
    subs: &[SubDeviceRef<'_, S>],
    limit: Duration,
) -> Result<(), UpError> {
    for s in subs {
        block_on(s.register_write(AL_CONTROL, 0x0004u16)).map_err(step("requesting SAFE-OP"))?;
    }
    let t0 = Instant::now();
    loop {
        let mut all = true;
        for (k, s) in subs.iter().enumerate() {
            let st: u16 = block_on(s.register_read(AL_STATUS)).map_err(step("reading the AL status"))?;
            if st & 0x10 != 0 {
                let code: u16 =
                    block_on(s.register_read(AL_STATUS_CODE)).map_err(step("reading the AL status code"))?;
                return Err(UpError::Refused {
                    sub: k,
                    state: "SAFE-OP",
                    code,
                });
            }
            all &= st & 0x0F == 0x04;
        }
        if all {
            return Ok(());
        }
        if t0.elapsed() > limit {
            // ethercrab's own transition names the state it waited for
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// PRE-OP → SAFE-OP → OP. With `sync0` (the period), SYNC0 is selected on the SubDevices
/// `sync_subs` (group indices) and configured with that period before SAFE-OP, and the group
/// exchanges with the system time distribution; the state changes wait up to `limit`.
pub fn to_op(
    md: &'static MainDevice<'static>,
    mut group: Group<PreOp>,
    sync_subs: &[usize],
    sync0: Option<Duration>,
    limit: Duration,
) -> Result<OpGroup, UpError> {
    let Some(period) = sync0 else {
        let g = block_on(group.into_pre_op_pdi(md)).map_err(step("configuring the process data"))?;
        safe_op(
            &(0..g.len()).filter_map(|i| g.subdevice(md, i).ok()).collect::<Vec<_>>(),
            limit,
        )?;
        let g = block_on(g.into_op(md)).map_err(step("PRE-OP → SAFE-OP → OP"))?;
        return Ok(OpGroup::Free(g));
    };
    for (k, mut s) in group.iter_mut(md).enumerate() {
        if sync_subs.contains(&k) {
            s.set_dc_sync(DcSync::Sync0);
        }
    }
    let g = block_on(group.into_pre_op_pdi(md)).map_err(step("configuring the process data"))?;
    let conf = DcConfiguration {
        start_delay: SYNC0_START_DELAY,
        sync0_period: period,
        sync0_shift: Duration::ZERO,
    };
    let g = block_on(g.configure_dc_sync(md, conf)).map_err(step("configuring SYNC0"))?;
    safe_op(
        &(0..g.len()).filter_map(|i| g.subdevice(md, i).ok()).collect::<Vec<_>>(),
        limit,
    )?;
    let g = block_on(g.request_into_op(md)).map_err(step("PRE-OP → SAFE-OP → OP"))?;
    // OP with SYNC0 running: process data (zero outputs) until every SubDevice is there
    let t0 = Instant::now();
    loop {
        let r = block_on(g.tx_rx_dc(md)).map_err(step("SAFE-OP → OP"))?;
        if r.all_op() {
            return Ok(OpGroup::Dc(g));
        }
        if t0.elapsed() > limit {
            let k = r
                .subdevice_states
                .iter()
                .position(|&s| s != SubDeviceState::Op)
                .unwrap_or(0);
            let code = g
                .subdevice(md, k)
                .ok()
                .and_then(|s| block_on(s.register_read::<u16>(AL_STATUS_CODE)).ok())
                .unwrap_or(0);
            return Err(UpError::Refused {
                sub: k,
                state: "OP",
                code,
            });
        }
        std::thread::sleep(period.min(Duration::from_millis(10)));
    }
}

/// SYNC0 as SubDevice `s` has it: activated (cyclic operation and SYNC0), its cycle (ns).
pub fn sync0_of<S: std::ops::Deref<Target = SubDevice>>(
    s: &SubDeviceRef<'_, S>,
) -> Result<(bool, u32), ethercrab::error::Error> {
    let act: u8 = block_on(s.register_read(DC_ACTIVATION))?;
    let cycle: u32 = block_on(s.register_read(DC_SYNC0_CYCLE))?;
    Ok((act & 0x03 == 0x03, cycle))
}

/// An AL status code in words (ETG.1000.6), for the codes a drive gives at a state change.
pub fn al_code_words(code: u16) -> &'static str {
    match code {
        0x0000 => "no error",
        0x0011 => "invalid requested state change",
        0x0016 => "invalid mailbox configuration",
        0x001B => "sync manager watchdog",
        0x001D => "invalid output configuration",
        0x001E => "invalid input configuration",
        0x0027 => "free run not supported",
        0x0028 => "synchronisation not supported",
        0x002C => "fatal sync error",
        0x0030 => "invalid DC SYNC configuration (the drive needs SYNC0)",
        0x0035 => "invalid DC sync cycle time",
        0x0036 => "invalid SYNC0 cycle time (not the drive's)",
        0x0037 => "invalid SYNC1 cycle time",
        _ => "see the drive's documentation",
    }
}
