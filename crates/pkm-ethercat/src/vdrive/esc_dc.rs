//! The virtual ESC's distributed clock: the registers a master uses to measure the ring's
//! delays, set each clock's offset, distribute the system time and start SYNC0, and the
//! drive's check of its SYNC0 configuration at PRE-OP → SAFE-OP.
//!
//! The local clock is the bus' virtual time ([`super::Esc::local_time`], set per frame by the
//! ring): the system time read at 0x0910 is that local time plus the offset at 0x0920, so the
//! clocks never drift and a run stays deterministic. A write to 0x0910 (FRMW / ARMW
//! distributing the reference's time) is compared with the local system time and the
//! difference kept at 0x092C (bit 31 set: the local copy is smaller); nothing else is steered.
//! SYNC0 pulses are not generated: the drive checks that SYNC0 is configured at its period,
//! and its plant still advances one period per process-data frame.

/// ESC features (0x0008): DC supported (bit 2), 64-bit DC (bit 3), enhanced DC sync (bit 8).
pub const FEATURES_DC: u16 = (1 << 2) | (1 << 3) | (1 << 8);
/// System time (64 bit): read, the local system time; written, the time to compare with.
pub const SYSTEM_TIME: usize = 0x0910;
/// Receive time of the ECAT processing unit (64 bit, latched with the port receive times).
pub const RECEIVE_TIME: usize = 0x0918;
/// System time offset (64 bit).
pub const OFFSET: usize = 0x0920;
/// System time transmission delay (32 bit).
pub const DELAY: usize = 0x0928;
/// System time difference (32 bit, sign and magnitude; read only).
pub const DIFFERENCE: usize = 0x092C;
/// Speed counter start (16 bit), speed counter difference (16 bit, read only), the filter
/// depths (8 bit each).
pub const FILTERS: usize = 0x0930;
/// Cyclic unit control (8 bit: SYNC out unit owned by the master when 0).
pub const CYCLIC_UNIT_CONTROL: usize = 0x0980;
/// Activation (8 bit): cyclic operation (bit 0), SYNC0 (bit 1), SYNC1 (bit 2).
pub const ACTIVATION: usize = 0x0981;
/// Start time of cyclic operation (64 bit, system time).
pub const SYNC0_START: usize = 0x0990;
/// SYNC0 cycle time (32 bit, ns).
pub const SYNC0_CYCLE: usize = 0x09A0;
/// SYNC1 cycle time (32 bit, ns).
pub const SYNC1_CYCLE: usize = 0x09A4;

/// AL status code: invalid DC SYNC configuration (the drive needs SYNC0, it is not active).
pub const AL_DC_SYNC_CONFIG: u16 = 0x0030;
/// AL status code: invalid SYNC0 cycle time (not the drive's period).
pub const AL_DC_SYNC0_CYCLE: u16 = 0x0036;

/// A virtual drive's distributed clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DcConfig {
    /// The ESC has a distributed clock (0x0008's DC bits); without it the DC registers read 0
    /// and a SYNC0 configuration is ignored.
    pub supported: bool,
    /// The drive refuses SAFE-OP unless SYNC0 is active (AL status code 0x0030).
    pub required: bool,
    /// The drive's period (ns): an active SYNC0 with another cycle is refused at SAFE-OP (AL
    /// status code 0x0036).
    pub period_ns: u32,
}

impl Default for DcConfig {
    /// Supported, not required, 1 ms.
    fn default() -> Self {
        DcConfig {
            supported: true,
            required: false,
            period_ns: 1_000_000,
        }
    }
}

/// SYNC0 as a drive has it configured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sync0 {
    /// Cyclic operation and SYNC0 are activated (0x0981 bits 0 and 1).
    pub active: bool,
    /// The SYNC0 cycle time (ns, 0x09A0).
    pub cycle_ns: u32,
    /// The start time (system time, ns, 0x0990).
    pub start_ns: u64,
}

fn le64(m: &[u8], a: usize) -> u64 {
    u64::from_le_bytes(m[a..a + 8].try_into().unwrap_or([0; 8]))
}

fn le32(m: &[u8], a: usize) -> u32 {
    u32::from_le_bytes(m[a..a + 4].try_into().unwrap_or([0; 4]))
}

impl super::Esc {
    /// Sets the drive's distributed clock (its feature bits, the filters' power-on values).
    pub fn set_dc(&mut self, dc: DcConfig) {
        self.dc = dc;
        let f = if dc.supported { FEATURES_DC } else { 0 };
        self.mem[0x0008..0x000A].copy_from_slice(&f.to_le_bytes());
        self.mem[0x0900..0x09B0].fill(0);
        if dc.supported {
            self.mem[FILTERS..FILTERS + 2].copy_from_slice(&0x1000u16.to_le_bytes());
            self.mem[FILTERS + 4] = 0x04;
            self.mem[FILTERS + 5] = 0x0C;
        }
    }

    /// The drive's distributed clock.
    pub fn dc(&self) -> DcConfig {
        self.dc
    }

    /// The local system time: the local time plus the offset (0x0920).
    pub fn system_time(&self) -> u64 {
        self.local_time.wrapping_add(le64(&self.mem, OFFSET))
    }

    /// SYNC0 as configured now.
    pub fn sync0(&self) -> Sync0 {
        Sync0 {
            active: self.mem[ACTIVATION] & 0x03 == 0x03,
            cycle_ns: le32(&self.mem, SYNC0_CYCLE),
            start_ns: le64(&self.mem, SYNC0_START),
        }
    }

    /// The last system time difference (ns, signed: received minus local).
    pub fn system_time_difference(&self) -> i64 {
        let v = le32(&self.mem, DIFFERENCE);
        let m = i64::from(v & 0x7FFF_FFFF);
        if v & 0x8000_0000 != 0 {
            m
        } else {
            -m
        }
    }

    /// `a` is a DC register of an ESC without a distributed clock.
    pub(super) fn dc_absent(&self, a: usize) -> bool {
        !self.dc.supported && (0x0900..0x09B0).contains(&a)
    }

    /// A DC register byte computed on reading (the system time), if `a` is one.
    pub(super) fn dc_read_byte(&self, a: usize) -> Option<u8> {
        (self.dc.supported && (SYSTEM_TIME..SYSTEM_TIME + 8).contains(&a))
            .then(|| self.system_time().to_le_bytes()[a - SYSTEM_TIME])
    }

    /// The DC registers a master cannot write: the receive times, the difference, the speed
    /// counter difference; all of them without a distributed clock.
    pub(super) fn dc_read_only(&self, a: usize) -> bool {
        if !(0x0900..0x09B0).contains(&a) {
            return false;
        }
        !self.dc.supported
            || (RECEIVE_TIME..RECEIVE_TIME + 8).contains(&a)
            || (DIFFERENCE..DIFFERENCE + 4).contains(&a)
            || (FILTERS + 2..FILTERS + 4).contains(&a)
    }

    /// After a write of `[a, end)`: a system time received (0x0910, 32 or 64 bit) is compared
    /// with the local system time plus the transmission delay (0x0928).
    pub(super) fn dc_after_write(&mut self, a: usize, end: usize) {
        if !(self.dc.supported && a <= SYSTEM_TIME && SYSTEM_TIME < end) {
            return;
        }
        let received = if end >= SYSTEM_TIME + 8 {
            le64(&self.mem, SYSTEM_TIME)
        } else {
            u64::from(le32(&self.mem, SYSTEM_TIME))
        };
        let local = self.system_time().wrapping_sub(u64::from(le32(&self.mem, DELAY)));
        let diff = if end >= SYSTEM_TIME + 8 {
            received.wrapping_sub(local) as i64
        } else {
            i64::from(received as u32) - i64::from(local as u32)
        };
        let mag = diff.unsigned_abs().min(0x7FFF_FFFF) as u32;
        let v = mag | if diff > 0 { 0x8000_0000 } else { 0 };
        self.mem[DIFFERENCE..DIFFERENCE + 4].copy_from_slice(&v.to_le_bytes());
    }

    /// Why the drive refuses PRE-OP → SAFE-OP for its SYNC0 configuration (an AL status code),
    /// if it does: an active SYNC0 whose cycle is not the drive's period (0x0036); SYNC0 not
    /// active on a drive that requires it (0x0030).
    pub(super) fn dc_config_error(&self) -> Option<u16> {
        if !self.dc.supported {
            return None;
        }
        let s = self.sync0();
        if s.active && s.cycle_ns != self.dc.period_ns {
            Some(AL_DC_SYNC0_CYCLE)
        } else if !s.active && self.dc.required {
            Some(AL_DC_SYNC_CONFIG)
        } else {
            None
        }
    }
}
