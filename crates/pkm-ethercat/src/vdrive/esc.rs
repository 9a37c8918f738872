//! One virtual SubDevice: the EtherCAT slave controller's memory (registers and process
//! RAM), its SII EEPROM, the AL state machine, sync managers and FMMUs, a CoE SDO mailbox and
//! the CiA 402 drive behind them. Frame processing ([`Esc::datagram`]) touches only memory
//! allocated at construction.

use std::time::{Duration, Instant};

pub use self::dc::{DcConfig, Sync0};
use super::sii::sii_image;
pub use super::sii::{Identity, MBX_IN, MBX_LEN, MBX_OUT, PD_IN, PD_OUT};
use crate::cia402::{DriveCommand, State};
use crate::sdo::{self, Inputs, RXPDO, RX_BYTES, TXPDO, TX_BYTES};

/// Bytes of ESC memory (registers 0x0000-0x0FFF, process RAM from 0x1000).
const MEM: usize = 0x2000;
/// AL states.
pub const AL_INIT: u8 = 1;
/// PRE-OP.
pub const AL_PREOP: u8 = 2;
/// BOOT.
pub const AL_BOOT: u8 = 3;
/// SAFE-OP.
pub const AL_SAFEOP: u8 = 4;
/// OP.
pub const AL_OP: u8 = 8;

#[derive(Clone, Copy, PartialEq, Eq)]
enum Access {
    Ro,
    Rw,
    /// Writable in PRE-OP only (PDO assignment and mapping).
    RwPreOp,
}

#[derive(Clone, Copy)]
struct Obj {
    index: u16,
    sub: u8,
    size: u8,
    value: u32,
    access: Access,
}

/// A virtual CiA 402 drive on a virtual ESC.
pub struct Esc {
    mem: Vec<u8>,
    sii: Vec<u16>,
    od: Vec<Obj>,
    sm_status: [u8; 4],
    scratch: Vec<u8>,
    /// The drive's CiA 402 state.
    pub drive: State,
    /// The controlword last applied.
    pub last_controlword: u16,
    /// Frames since a quick stop started.
    quick_stop_frames: u32,
    /// The drive's error code (0x603F).
    pub error_code: u16,
    /// Outputs were written by process data in OP during the current frame.
    pub pd_written: bool,
    /// Fault injection: this SubDevice does not count the working counter of process data.
    pub drop_wkc: bool,
    /// Local clock (ns), advanced by the bus per frame.
    pub local_time: u64,
    /// When process data last reached the outputs (the sync-manager watchdog's trigger).
    last_pd: Option<Instant>,
    dc: DcConfig,
}

/// Frames a quick stop lasts before the drive is in switch on disabled.
pub const QUICK_STOP_FRAMES: u32 = 10;

fn obj(index: u16, sub: u8, size: u8, value: u32, access: Access) -> Obj {
    Obj {
        index,
        sub,
        size,
        value,
        access,
    }
}

impl Esc {
    /// A drive at power-on (INIT, switch on disabled) with `id`; `last` says whether it is
    /// the last on the ring (its port 1 is open).
    pub fn new(id: Identity, last: bool) -> Esc {
        let mut e = Esc {
            mem: vec![0; MEM],
            sii: sii_image(&id),
            od: Vec::new(),
            sm_status: [0; 4],
            scratch: vec![0; 2048],
            drive: State::NotReadyToSwitchOn.initialised(),
            last_controlword: 0,
            quick_stop_frames: 0,
            error_code: 0,
            pd_written: false,
            drop_wkc: false,
            local_time: 0,
            last_pd: None,
            dc: DcConfig::default(),
        };
        use Access::*;
        let mut od = vec![
            obj(0x1000, 0, 4, 0x0002_0192, Ro),
            obj(0x1018, 0, 1, 4, Ro),
            obj(0x1018, 1, 4, id.vendor, Ro),
            obj(0x1018, 2, 4, id.product, Ro),
            obj(0x1018, 3, 4, id.revision, Ro),
            obj(0x1018, 4, 4, id.serial, Ro),
            // sync manager communication types: mailbox out, in, process data out, in
            obj(0x1C00, 0, 1, 4, Ro),
            obj(0x1C00, 1, 1, 1, Ro),
            obj(0x1C00, 2, 1, 2, Ro),
            obj(0x1C00, 3, 1, 3, Ro),
            obj(0x1C00, 4, 1, 4, Ro),
            obj(sdo::SM2_ASSIGN, 0, 1, 1, RwPreOp),
            obj(sdo::SM2_ASSIGN, 1, 2, sdo::RXPDO_MAPPING as u32, RwPreOp),
            obj(sdo::SM3_ASSIGN, 0, 1, 1, RwPreOp),
            obj(sdo::SM3_ASSIGN, 1, 2, sdo::TXPDO_MAPPING as u32, RwPreOp),
            obj(sdo::RXPDO_MAPPING, 0, 1, RXPDO.len() as u32, RwPreOp),
            obj(sdo::TXPDO_MAPPING, 0, 1, TXPDO.len() as u32, RwPreOp),
            obj(sdo::CONTROLWORD, 0, 2, 0, Rw),
            obj(sdo::STATUSWORD, 0, 2, 0, Ro),
            obj(sdo::ERROR_CODE, 0, 2, 0, Ro),
            obj(sdo::MODES_OF_OPERATION, 0, 1, 0, Rw),
            obj(sdo::MODES_OF_OPERATION_DISPLAY, 0, 1, 0, Ro),
            obj(sdo::POSITION_ACTUAL, 0, 4, 0, Ro),
            obj(sdo::VELOCITY_ACTUAL, 0, 4, 0, Ro),
            obj(sdo::TARGET_TORQUE, 0, 2, 0, Rw),
            obj(sdo::MAX_TORQUE, 0, 2, 1000, Rw),
            obj(sdo::RATED_TORQUE, 0, 4, 1000, Rw),
            obj(sdo::TORQUE_ACTUAL, 0, 2, 0, Ro),
        ];
        for s in 1..=8u8 {
            let rx = RXPDO.get(s as usize - 1).copied().unwrap_or(0);
            let tx = TXPDO.get(s as usize - 1).copied().unwrap_or(0);
            od.push(obj(sdo::RXPDO_MAPPING, s, 4, rx, RwPreOp));
            od.push(obj(sdo::TXPDO_MAPPING, s, 4, tx, RwPreOp));
        }
        e.od = od;
        // registers at power-on
        e.mem[0x0000] = 0x11; // type
        e.mem[0x0004] = 3; // FMMUs
        e.mem[0x0005] = 4; // sync managers
        e.mem[0x0006] = (MEM / 1024) as u8; // RAM (KiB)
        e.mem[0x0007] = 0x0F; // port descriptors: two EBUS/MII ports
        e.mem[0x0012..0x0014].copy_from_slice(&id.alias.to_le_bytes());
        // DL status: link and communication on port 0; on port 1 unless last
        let mut dl: u16 = (1 << 4) | (1 << 9);
        if !last {
            dl |= (1 << 5) | (1 << 11);
        } else {
            dl |= 1 << 10; // loop closed on port 1
        }
        e.mem[0x0110..0x0112].copy_from_slice(&dl.to_le_bytes());
        e.set_al(AL_INIT, false, 0);
        // SII: 8-byte reads
        e.mem[0x0502] = 1 << 6;
        // watchdog divider (100 µs) and process data watchdog time (100 ms), as at power-on
        e.mem[0x0400..0x0402].copy_from_slice(&2498u16.to_le_bytes());
        e.mem[0x0420..0x0422].copy_from_slice(&1000u16.to_le_bytes());
        e.set_inputs(&Inputs::default());
        e.set_dc(DcConfig::default());
        e
    }

    /// The AL state (without the error flag).
    pub fn al_state(&self) -> u8 {
        self.mem[0x0130] & 0x0F
    }

    /// The AL status code.
    pub fn al_code(&self) -> u16 {
        u16::from_le_bytes([self.mem[0x0134], self.mem[0x0135]])
    }

    fn set_al(&mut self, state: u8, error: bool, code: u16) {
        self.mem[0x0130] = state | if error { 0x10 } else { 0 };
        self.mem[0x0131] = 0;
        self.mem[0x0134..0x0136].copy_from_slice(&code.to_le_bytes());
        if state != AL_OP && self.drive.applies_torque() {
            // leaving OP takes the power off the motor
            self.drive = State::SwitchOnDisabled;
        }
    }

    /// Fault injection: the SubDevice drops to `state` with an error and `code` (0x001B: sync
    /// manager watchdog).
    pub fn force_al(&mut self, state: u8, code: u16) {
        self.set_al(state, true, code);
    }

    /// The process data watchdog time: 0x0420 × (divider 0x0400 + 2) × 40 ns; `None` when it
    /// is off (SM2's watchdog bit clear, or a time of 0).
    pub fn watchdog_time(&self) -> Option<Duration> {
        let sm2_control = self.mem[0x0810 + 4];
        let divider = u16::from_le_bytes([self.mem[0x0400], self.mem[0x0401]]) as u64;
        let time = u16::from_le_bytes([self.mem[0x0420], self.mem[0x0421]]) as u64;
        (sm2_control & 0x40 != 0 && time > 0).then(|| Duration::from_nanos(time * (divider + 2) * 40))
    }

    /// The sync-manager watchdog at `now`: when process data has not reached the outputs for
    /// longer than [`Esc::watchdog_time`] in OP, the outputs are cleared and the SubDevice
    /// drops to SAFE-OP with AL status code 0x001B, which takes the power off the motor.
    /// Returns how long the outputs went without process data when it expires now.
    pub fn check_watchdog(&mut self, now: Instant) -> Option<Duration> {
        let limit = self.watchdog_time()?;
        let quiet = now.saturating_duration_since(self.last_pd?);
        if self.al_state() != AL_OP || quiet <= limit {
            return None;
        }
        self.last_pd = None;
        self.mem[PD_OUT as usize..PD_OUT as usize + RX_BYTES].fill(0);
        self.force_al(AL_SAFEOP, 0x001B);
        Some(quiet)
    }

    /// Fault injection: the drive raises a fault with `code` (0x603F).
    pub fn raise_fault(&mut self, code: u16) {
        self.drive = self.drive.on_fault();
        self.error_code = code;
    }

    fn od_get(&self, index: u16, sub: u8) -> Option<&Obj> {
        self.od.iter().find(|o| o.index == index && o.sub == sub)
    }

    fn od_set(&mut self, index: u16, sub: u8, value: u32) {
        if let Some(o) = self.od.iter_mut().find(|o| o.index == index && o.sub == sub) {
            o.value = value;
        }
    }

    /// An object's value.
    pub fn od_value(&self, index: u16, sub: u8) -> Option<u32> {
        self.od_get(index, sub).map(|o| o.value)
    }

    /// The outputs (controlword, target torque in per mille).
    pub fn outputs(&self) -> (u16, i16) {
        let b = &self.mem[PD_OUT as usize..PD_OUT as usize + RX_BYTES];
        (u16::from_le_bytes([b[0], b[1]]), i16::from_le_bytes([b[2], b[3]]))
    }

    /// Writes the inputs image (and the objects behind it).
    pub fn set_inputs(&mut self, i: &Inputs) {
        let a = PD_IN as usize;
        i.pack(&mut self.mem[a..a + TX_BYTES]);
        self.od_set(sdo::STATUSWORD, 0, i.statusword as u32);
        self.od_set(sdo::POSITION_ACTUAL, 0, i.position as u32);
        self.od_set(sdo::VELOCITY_ACTUAL, 0, i.velocity as u32);
        self.od_set(sdo::TORQUE_ACTUAL, 0, i.torque as u16 as u32);
        self.od_set(sdo::ERROR_CODE, 0, self.error_code as u32);
    }

    /// The statusword the drive shows now.
    pub fn statusword(&self) -> u16 {
        // bit 9: remote (the controlword is obeyed)
        self.drive.statusword() | (1 << 9)
    }

    /// The torque limit (per mille, 0x6072).
    pub fn max_torque(&self) -> u16 {
        self.od_value(sdo::MAX_TORQUE, 0).unwrap_or(0) as u16
    }

    /// The drive's step after a frame: the controlword of the outputs (when process data
    /// reached it in OP), then the automatic transitions.
    pub fn after_frame(&mut self) {
        if self.pd_written {
            let (cw, torque) = self.outputs();
            self.od_set(sdo::CONTROLWORD, 0, cw as u32);
            self.od_set(sdo::TARGET_TORQUE, 0, torque as u16 as u32);
            let edge =
                cw & crate::cia402::CW_FAULT_RESET != 0 && self.last_controlword & crate::cia402::CW_FAULT_RESET == 0;
            let cmd = DriveCommand::from_controlword(cw);
            let mode = self.od_value(sdo::MODES_OF_OPERATION, 0).unwrap_or(0) as u8 as i8;
            let before = self.drive;
            let mut next = self.drive.on_command(cmd, edge);
            // only cyclic synchronous torque is implemented: no enable in another mode
            if next == State::OperationEnabled && before != State::OperationEnabled && mode != sdo::MODE_CST {
                next = before;
            }
            if before == State::Fault && next != State::Fault {
                self.error_code = 0;
            }
            self.drive = next;
            self.last_controlword = cw;
        }
        match self.drive {
            State::FaultReactionActive => self.drive = State::Fault,
            State::QuickStopActive => {
                self.quick_stop_frames += 1;
                if self.quick_stop_frames >= QUICK_STOP_FRAMES {
                    self.drive = self.drive.quick_stop_done();
                }
            }
            _ => self.quick_stop_frames = 0,
        }
        let mode = self.od_value(sdo::MODES_OF_OPERATION, 0).unwrap_or(0);
        self.od_set(sdo::MODES_OF_OPERATION_DISPLAY, 0, mode);
        self.pd_written = false;
    }

    /// Processes one datagram as it passes: `cmd` the EtherCAT command, `adp`/`ado` the
    /// address (auto-increment position, incremented here as the frame passes, or configured
    /// address), `logical` the logical address of LRD/LWR/LRW.
    pub fn datagram(&mut self, cmd: u8, adp: &mut u16, ado: u16, logical: u32, data: &mut [u8], wkc: &mut u16) {
        let station = u16::from_le_bytes([self.mem[0x0010], self.mem[0x0011]]);
        match cmd {
            // APRD, APWR, APRW, ARMW
            1..=3 | 13 => {
                let me = *adp == 0;
                *adp = adp.wrapping_add(1);
                if me {
                    self.physical(if cmd == 13 { 1 } else { cmd }, ado, data, wkc);
                } else if cmd == 13 {
                    self.physical(2, ado, data, wkc);
                }
            }
            // FPRD, FPWR, FPRW, FRMW
            4..=6 | 14 => {
                if *adp == station {
                    self.physical(
                        match cmd {
                            4 | 14 => 1,
                            5 => 2,
                            _ => 3,
                        },
                        ado,
                        data,
                        wkc,
                    );
                } else if cmd == 14 {
                    self.physical(2, ado, data, wkc);
                }
            }
            // BRD, BWR, BRW
            7 => {
                // a broadcast read ORs the SubDevices' memory into the data
                let a = ado as usize;
                for (k, d) in data.iter_mut().enumerate() {
                    *d |= self.read_byte(a + k);
                }
                self.after_read(ado, data.len());
                *wkc = wkc.wrapping_add(1);
            }
            8 => self.physical(2, ado, data, wkc),
            9 => self.physical(3, ado, data, wkc),
            // LRD, LWR, LRW
            10..=12 => self.logical(cmd, logical, data, wkc),
            _ => {}
        }
    }

    /// 1 read, 2 write, 3 read-write.
    fn physical(&mut self, op: u8, ado: u16, data: &mut [u8], wkc: &mut u16) {
        let a = ado as usize;
        if self.dc_absent(a) {
            return; // no distributed clock: its registers are not there (no working counter)
        }
        let n = data.len().min(self.scratch.len());
        match op {
            1 => {
                for k in 0..n {
                    data[k] = self.read_byte(a + k);
                }
                self.after_read(ado, n);
                *wkc = wkc.wrapping_add(1);
            }
            2 => {
                self.write(ado, &data[..n]);
                *wkc = wkc.wrapping_add(1);
            }
            _ => {
                self.scratch[..n].copy_from_slice(&data[..n]);
                for k in 0..n {
                    data[k] = self.read_byte(a + k);
                }
                self.after_read(ado, n);
                let mut tmp = std::mem::take(&mut self.scratch);
                self.write(ado, &tmp[..n]);
                std::mem::swap(&mut self.scratch, &mut tmp);
                *wkc = wkc.wrapping_add(3);
            }
        }
    }

    fn read_byte(&self, a: usize) -> u8 {
        if (0x0805..0x0805 + 4 * 8).contains(&a) && (a - 0x0805).is_multiple_of(8) {
            return self.sm_status[(a - 0x0805) / 8];
        }
        if let Some(b) = self.dc_read_byte(a) {
            return b;
        }
        self.mem.get(a).copied().unwrap_or(0)
    }

    fn writable(&self, a: usize) -> bool {
        !(a < 0x0010
            || self.dc_read_only(a)
            || (0x0110..0x0120).contains(&a)
            || (0x0130..0x0140).contains(&a)
            || ((0x0800..0x0820).contains(&a) && (a - 0x0800) % 8 == 5)
            || a >= MEM)
    }

    fn write(&mut self, ado: u16, data: &[u8]) {
        let a = ado as usize;
        for (k, &d) in data.iter().enumerate() {
            if self.writable(a + k) {
                self.mem[a + k] = d;
            }
        }
        let end = a + data.len();
        let covers = |r: usize| a <= r && r < end;
        if covers(0x0120) {
            self.al_request(self.mem[0x0120]);
        }
        if covers(0x0502) || covers(0x0503) {
            self.sii_command();
        }
        if covers(0x0900) {
            // latch the receive times
            let t = self.local_time;
            self.mem[0x0900..0x0904].copy_from_slice(&(t as u32).to_le_bytes());
            self.mem[0x0904..0x0908].copy_from_slice(&((t + 100) as u32).to_le_bytes());
            self.mem[0x0918..0x0920].copy_from_slice(&t.to_le_bytes());
        }
        self.dc_after_write(a, end);
        if let Some((start, len)) = self.sm_area(0) {
            if covers(start + len - 1) {
                self.sm_status[0] |= 1 << 3;
                self.mailbox();
                self.sm_status[0] &= !(1 << 3);
            }
        }
    }

    fn after_read(&mut self, ado: u16, n: usize) {
        let a = ado as usize;
        if let Some((start, len)) = self.sm_area(1) {
            let last = start + len - 1;
            if a <= last && last < a + n {
                self.sm_status[1] &= !(1 << 3);
            }
        }
    }

    /// Start and length of an enabled sync manager's area.
    fn sm_area(&self, i: usize) -> Option<(usize, usize)> {
        let r = 0x0800 + 8 * i;
        let start = u16::from_le_bytes([self.mem[r], self.mem[r + 1]]) as usize;
        let len = u16::from_le_bytes([self.mem[r + 2], self.mem[r + 3]]) as usize;
        (self.mem[r + 6] & 1 == 1 && len > 0).then_some((start, len))
    }

    fn logical(&mut self, cmd: u8, logical: u32, data: &mut [u8], wkc: &mut u16) {
        let al = self.al_state();
        if al != AL_SAFEOP && al != AL_OP {
            return;
        }
        let (mut read, mut wrote) = (false, false);
        for f in 0..3 {
            let r = 0x0600 + 16 * f;
            let m = &self.mem[r..r + 16];
            if m[12] & 1 == 0 {
                continue;
            }
            let lstart = u32::from_le_bytes([m[0], m[1], m[2], m[3]]) as u64;
            let len = u16::from_le_bytes([m[4], m[5]]) as u64;
            let phys = u16::from_le_bytes([m[8], m[9]]) as usize;
            let ty = m[11];
            let (d0, d1) = (logical as u64, logical as u64 + data.len() as u64);
            let (o0, o1) = (lstart.max(d0), (lstart + len).min(d1));
            if o0 >= o1 {
                continue;
            }
            for x in o0..o1 {
                let p = phys + (x - lstart) as usize;
                let di = (x - d0) as usize;
                if p >= MEM {
                    continue;
                }
                if ty & 2 != 0 && (cmd == 11 || cmd == 12) && al == AL_OP {
                    self.mem[p] = data[di];
                    wrote = true;
                }
                if ty & 1 != 0 && (cmd == 10 || cmd == 12) {
                    data[di] = self.mem[p];
                    read = true;
                }
            }
        }
        if wrote {
            self.pd_written = true;
            self.last_pd = Some(Instant::now());
        }
        if self.drop_wkc {
            return;
        }
        let add = match cmd {
            12 => (read as u16) + 2 * (wrote as u16),
            _ => (read || wrote) as u16,
        };
        *wkc = wkc.wrapping_add(add);
    }

    fn al_request(&mut self, v: u8) {
        let want = v & 0x0F;
        let ack = v & 0x10 != 0;
        let cur = self.al_state();
        let err = self.mem[0x0130] & 0x10 != 0;
        if err && !ack && want > cur {
            return;
        }
        let ok = |e: &mut Esc, s: u8| e.set_al(s, false, 0);
        match (cur, want) {
            (_, AL_INIT) => {
                ok(self, AL_INIT);
                self.sm_status = [0; 4];
            }
            (AL_INIT, AL_PREOP) => {
                let good = self.sm_area(0) == Some((MBX_OUT as usize, MBX_LEN as usize))
                    && self.sm_area(1) == Some((MBX_IN as usize, MBX_LEN as usize));
                if good {
                    ok(self, AL_PREOP)
                } else {
                    // invalid mailbox configuration
                    self.set_al(cur, true, 0x0016)
                }
            }
            (AL_PREOP | AL_SAFEOP | AL_OP, AL_PREOP) => ok(self, AL_PREOP),
            (AL_PREOP, AL_SAFEOP) => match self.pdo_config_error().or_else(|| self.dc_config_error()) {
                None => ok(self, AL_SAFEOP),
                Some(code) => self.set_al(cur, true, code),
            },
            (AL_SAFEOP | AL_OP, AL_SAFEOP) => ok(self, AL_SAFEOP),
            (AL_SAFEOP | AL_OP, AL_OP) => ok(self, AL_OP),
            (_, AL_BOOT) => self.set_al(cur, true, 0x0013),
            _ => self.set_al(cur, true, 0x0011),
        }
    }

    /// Why the process data configuration is refused (AL status code), if it is.
    fn pdo_config_error(&self) -> Option<u16> {
        let v = |i, s| self.od_value(i, s).unwrap_or(u32::MAX);
        let rx_ok = v(sdo::SM2_ASSIGN, 0) == 1
            && v(sdo::SM2_ASSIGN, 1) == sdo::RXPDO_MAPPING as u32
            && v(sdo::RXPDO_MAPPING, 0) == RXPDO.len() as u32
            && RXPDO
                .iter()
                .enumerate()
                .all(|(k, m)| v(sdo::RXPDO_MAPPING, k as u8 + 1) == *m)
            && self.sm_area(2) == Some((PD_OUT as usize, RX_BYTES));
        let tx_ok = v(sdo::SM3_ASSIGN, 0) == 1
            && v(sdo::SM3_ASSIGN, 1) == sdo::TXPDO_MAPPING as u32
            && v(sdo::TXPDO_MAPPING, 0) == TXPDO.len() as u32
            && TXPDO
                .iter()
                .enumerate()
                .all(|(k, m)| v(sdo::TXPDO_MAPPING, k as u8 + 1) == *m)
            && self.sm_area(3) == Some((PD_IN as usize, TX_BYTES));
        if !rx_ok {
            Some(0x001D) // invalid output configuration
        } else if !tx_ok {
            Some(0x001E) // invalid input configuration
        } else {
            None
        }
    }

    fn sii_command(&mut self) {
        let ctl = u16::from_le_bytes([self.mem[0x0502], self.mem[0x0503]]);
        if ctl & (1 << 8) != 0 {
            let addr =
                u32::from_le_bytes([self.mem[0x0504], self.mem[0x0505], self.mem[0x0506], self.mem[0x0507]]) as usize;
            for w in 0..4 {
                let word = self.sii.get(addr + w).copied().unwrap_or(0xFFFF);
                self.mem[0x0508 + 2 * w..0x0508 + 2 * w + 2].copy_from_slice(&word.to_le_bytes());
            }
        }
        // done at once: no busy, no error, 8-byte reads
        self.mem[0x0502] = (self.mem[0x0502] & 0x01) | (1 << 6);
        self.mem[0x0503] = 0;
    }

    /// A mailbox request arrived in SM0: answer CoE SDO requests in SM1.
    fn mailbox(&mut self) {
        let a = MBX_OUT as usize;
        let req: [u8; 20] = {
            let mut r = [0u8; 20];
            r.copy_from_slice(&self.mem[a..a + 20]);
            r
        };
        let mtype = req[5] & 0x0F;
        let counter = req[5] & 0x70;
        let service = req[7] >> 4;
        if mtype != 3 || service != 2 {
            return; // only CoE SDO requests
        }
        let cmd = req[8];
        let index = u16::from_le_bytes([req[9], req[10]]);
        let sub = req[11];
        let mut resp = [0u8; 16];
        resp[0..2].copy_from_slice(&10u16.to_le_bytes());
        resp[5] = 0x03 | counter;
        resp[6] = 0;
        resp[7] = 3 << 4; // SDO response
        resp[9..11].copy_from_slice(&index.to_le_bytes());
        resp[11] = sub;
        let abort = |resp: &mut [u8; 16], code: u32| {
            // an abort is an SDO request (ETG.1000.6), not a response
            resp[7] = 2 << 4;
            resp[8] = 0x80;
            resp[12..16].copy_from_slice(&code.to_le_bytes());
        };
        let preop = self.al_state() == AL_PREOP;
        if cmd & 0x10 != 0 {
            abort(&mut resp, 0x0601_0000); // complete access unsupported
        } else {
            match cmd >> 5 {
                // initiate upload (read)
                2 => match self.od_get(index, sub) {
                    Some(o) => {
                        let n = o.size;
                        resp[8] = 0x40 | ((4 - n) << 2) | 0x03;
                        resp[12..16].copy_from_slice(&o.value.to_le_bytes());
                    }
                    None => abort(&mut resp, self.missing(index)),
                },
                // initiate download (write)
                1 => {
                    let (len, value) = if cmd & 0x02 != 0 {
                        let n = if cmd & 0x01 != 0 { 4 - ((cmd >> 2) & 3) } else { 4 };
                        (n, u32::from_le_bytes([req[12], req[13], req[14], req[15]]))
                    } else {
                        let n = u32::from_le_bytes([req[12], req[13], req[14], req[15]]);
                        (n.min(4) as u8, u32::from_le_bytes([req[16], req[17], req[18], req[19]]))
                    };
                    let value = if len < 4 {
                        value & ((1u32 << (8 * len as u32)) - 1)
                    } else {
                        value
                    };
                    match self.od_get(index, sub).copied() {
                        None => abort(&mut resp, self.missing(index)),
                        Some(o) if o.access == Access::Ro => abort(&mut resp, 0x0601_0002),
                        Some(o) if o.access == Access::RwPreOp && !preop => abort(&mut resp, 0x0800_0022),
                        Some(o) if o.size != len => abort(&mut resp, 0x0607_0010),
                        Some(_) => {
                            self.od_set(index, sub, value);
                            resp[8] = 0x60;
                        }
                    }
                }
                _ => abort(&mut resp, 0x0504_0001), // command not valid
            }
        }
        let b = MBX_IN as usize;
        self.mem[b..b + MBX_LEN as usize].fill(0);
        self.mem[b..b + 16].copy_from_slice(&resp);
        self.sm_status[1] |= 1 << 3;
    }

    fn missing(&self, index: u16) -> u32 {
        if self.od.iter().any(|o| o.index == index) {
            0x0609_0011 // subindex does not exist
        } else {
            0x0602_0000 // object does not exist
        }
    }
}

/// The distributed clock's registers.
#[path = "esc_dc.rs"]
pub mod dc;

#[cfg(test)]
#[path = "esc_tests.rs"]
mod tests;
