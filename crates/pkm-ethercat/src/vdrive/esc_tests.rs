//! The virtual ESC's unit tests: SII reads, the AL states and the SDO mailbox, process data
//! over LRW driving the CiA 402 state machine, the sync-manager watchdog.

use std::time::{Duration, Instant};

use super::*;

fn esc() -> Esc {
    Esc::new(
        Identity {
            vendor: 0x504B4D00,
            product: 0x402,
            revision: 1,
            serial: 7,
            alias: 0x1234,
        },
        true,
    )
}

fn wr(e: &mut Esc, ado: u16, data: &[u8]) -> u16 {
    let mut d = data.to_vec();
    let mut wkc = 0;
    let mut adp = 0;
    e.datagram(2, &mut adp, ado, 0, &mut d, &mut wkc);
    assert_eq!(adp, 1, "auto-increment");
    wkc
}

fn rd(e: &mut Esc, ado: u16, n: usize) -> Vec<u8> {
    let mut d = vec![0; n];
    let mut wkc = 0;
    let mut adp = 0;
    e.datagram(1, &mut adp, ado, 0, &mut d, &mut wkc);
    assert_eq!(wkc, 1);
    d
}

#[test]
fn sii_reads_give_the_identity() {
    let mut e = esc();
    // read words 8..11: vendor and product
    wr(&mut e, 0x0502, &[0x00, 0x01, 0x08, 0, 0, 0]);
    let ctl = rd(&mut e, 0x0502, 2);
    assert_eq!(ctl[1] & 0x80, 0, "not busy");
    assert_ne!(ctl[0] & 0x40, 0, "8-byte reads");
    let d = rd(&mut e, 0x0508, 8);
    assert_eq!(u32::from_le_bytes([d[0], d[1], d[2], d[3]]), 0x504B4D00);
    assert_eq!(u32::from_le_bytes([d[4], d[5], d[6], d[7]]), 0x402);
    assert_eq!(
        u16::from_le_bytes([rd(&mut e, 0x0012, 2)[0], rd(&mut e, 0x0012, 2)[1]]),
        0x1234
    );
}

fn configure_mailbox(e: &mut Esc) {
    wr(e, 0x0800, &[0x00, 0x10, 128, 0, 0x26, 0, 1, 0]);
    wr(e, 0x0808, &[0x80, 0x10, 128, 0, 0x22, 0, 1, 0]);
}

fn sdo(e: &mut Esc, cmd: u8, index: u16, sub: u8, data: u32) -> [u8; 16] {
    let mut m = vec![0u8; 128];
    m[0] = 10;
    m[5] = 0x03 | 0x10;
    m[7] = 0x20;
    m[8] = cmd;
    m[9..11].copy_from_slice(&index.to_le_bytes());
    m[11] = sub;
    m[12..16].copy_from_slice(&data.to_le_bytes());
    wr(e, MBX_OUT, &m);
    assert_ne!(rd(e, 0x080D, 1)[0] & 0x08, 0, "response waiting");
    let r = rd(e, MBX_IN, 128);
    assert_eq!(rd(e, 0x080D, 1)[0] & 0x08, 0, "read clears it");
    let mut out = [0u8; 16];
    out.copy_from_slice(&r[..16]);
    out
}

#[test]
fn al_states_and_the_sdo_mailbox() {
    let mut e = esc();
    assert_eq!(e.al_state(), AL_INIT);
    // PRE-OP needs the mailboxes
    wr(&mut e, 0x0120, &[AL_PREOP, 0]);
    assert_eq!(e.al_state(), AL_INIT);
    assert_eq!(e.al_code(), 0x0016);
    assert_ne!(rd(&mut e, 0x0130, 1)[0] & 0x10, 0);
    configure_mailbox(&mut e);
    wr(&mut e, 0x0120, &[AL_PREOP | 0x10, 0]);
    assert_eq!(e.al_state(), AL_PREOP);
    assert_eq!(e.al_code(), 0);
    // read the vendor id
    let r = sdo(&mut e, 0x40, 0x1018, 1, 0);
    assert_eq!(r[7] >> 4, 3);
    assert_eq!(r[8], 0x43);
    assert_eq!(u32::from_le_bytes([r[12], r[13], r[14], r[15]]), 0x504B4D00);
    // write the mode (1 byte, expedited) and read it back
    let r = sdo(&mut e, 0x2F, 0x6060, 0, 10);
    assert_eq!(r[8], 0x60);
    assert_eq!(e.od_value(0x6060, 0), Some(10));
    // a wrong length, a read-only object, a missing object and subindex are aborted
    let code = |r: [u8; 16]| (r[7] >> 4, r[8], u32::from_le_bytes([r[12], r[13], r[14], r[15]]));
    assert_eq!(code(sdo(&mut e, 0x2B, 0x6060, 0, 10)), (2, 0x80, 0x0607_0010));
    assert_eq!(code(sdo(&mut e, 0x2B, 0x6041, 0, 1)), (2, 0x80, 0x0601_0002));
    assert_eq!(code(sdo(&mut e, 0x40, 0x7777, 0, 0)), (2, 0x80, 0x0602_0000));
    assert_eq!(code(sdo(&mut e, 0x40, 0x1018, 9, 0)), (2, 0x80, 0x0609_0011));
    // SAFE-OP needs the process data sync managers as mapped
    wr(&mut e, 0x0120, &[AL_SAFEOP, 0]);
    assert_eq!((e.al_state(), e.al_code()), (AL_PREOP, 0x001D));
    wr(&mut e, 0x0810, &[0x00, 0x11, 4, 0, 0x64, 0, 1, 0]);
    wr(&mut e, 0x0818, &[0x80, 0x11, 12, 0, 0x20, 0, 1, 0]);
    wr(&mut e, 0x0120, &[AL_SAFEOP | 0x10, 0]);
    assert_eq!((e.al_state(), e.al_code()), (AL_SAFEOP, 0));
    // mapping objects are not writable outside PRE-OP
    assert_eq!(code(sdo(&mut e, 0x2F, 0x1C12, 0, 0)), (2, 0x80, 0x0800_0022));
    wr(&mut e, 0x0120, &[AL_OP, 0]);
    assert_eq!(e.al_state(), AL_OP);
    // bootstrap is refused
    wr(&mut e, 0x0120, &[AL_BOOT, 0]);
    assert_eq!((e.al_state(), e.al_code()), (AL_OP, 0x0013));
}

#[test]
fn process_data_over_lrw_drives_the_state_machine() {
    let mut e = esc();
    configure_mailbox(&mut e);
    wr(&mut e, 0x0120, &[AL_PREOP, 0]);
    sdo(&mut e, 0x2F, 0x6060, 0, 10);
    wr(&mut e, 0x0810, &[0x00, 0x11, 4, 0, 0x64, 0, 1, 0]);
    wr(&mut e, 0x0818, &[0x80, 0x11, 12, 0, 0x20, 0, 1, 0]);
    // FMMU0: logical 0..4 → outputs (write), FMMU1: logical 4..16 ← inputs (read)
    wr(&mut e, 0x0600, &[0, 0, 0, 0, 4, 0, 0, 7, 0x00, 0x11, 0, 2, 1, 0, 0, 0]);
    wr(&mut e, 0x0610, &[4, 0, 0, 0, 12, 0, 0, 7, 0x80, 0x11, 0, 1, 1, 0, 0, 0]);
    wr(&mut e, 0x0120, &[AL_SAFEOP, 0]);
    wr(&mut e, 0x0120, &[AL_OP, 0]);
    assert_eq!(e.al_state(), AL_OP);
    let lrw = |e: &mut Esc, cw: u16, t: i16| {
        let mut d = [0u8; 16];
        d[0..2].copy_from_slice(&cw.to_le_bytes());
        d[2..4].copy_from_slice(&t.to_le_bytes());
        let mut wkc = 0;
        let mut adp = 0;
        e.datagram(12, &mut adp, 0, 0, &mut d, &mut wkc);
        assert_eq!(wkc, 3);
        e.after_frame();
        let i = Inputs {
            statusword: e.statusword(),
            ..Default::default()
        };
        e.set_inputs(&i);
        Inputs::unpack(&d[4..16])
    };
    lrw(&mut e, 0x06, 0);
    assert_eq!(e.drive, State::ReadyToSwitchOn);
    lrw(&mut e, 0x07, 0);
    lrw(&mut e, 0x0F, 0);
    assert_eq!(e.drive, State::OperationEnabled);
    let i = lrw(&mut e, 0x0F, 55);
    assert_eq!(State::from_statusword(i.statusword), Some(State::OperationEnabled));
    assert_eq!(e.outputs(), (0x0F, 55));
    // a fault, then its reset
    e.raise_fault(0x7300);
    e.after_frame();
    assert_eq!(e.drive, State::Fault);
    lrw(&mut e, 0x80, 0);
    assert_eq!(e.drive, State::SwitchOnDisabled);
    assert_eq!(e.error_code, 0);
    // leaving OP takes the power off
    lrw(&mut e, 0x06, 0);
    lrw(&mut e, 0x0F, 0);
    assert_eq!(e.drive, State::OperationEnabled);
    e.force_al(AL_SAFEOP, 0x001B);
    assert_eq!(e.drive, State::SwitchOnDisabled);
    // in SAFE-OP the outputs are not written: the working counter shows it
    let mut d = [0u8; 16];
    let (mut wkc, mut adp) = (0, 0);
    e.datagram(12, &mut adp, 0, 0, &mut d, &mut wkc);
    assert_eq!(wkc, 1);
}

#[test]
fn the_sync_manager_watchdog_takes_the_power_off_a_drive_without_process_data() {
    let mut e = esc();
    configure_mailbox(&mut e);
    wr(&mut e, 0x0120, &[AL_PREOP, 0]);
    sdo(&mut e, 0x2F, 0x6060, 0, 10);
    // SM2 with its watchdog bit (0x40), 10 ms (divider 2498: 100 µs units)
    wr(&mut e, 0x0810, &[0x00, 0x11, 4, 0, 0x64, 0, 1, 0]);
    wr(&mut e, 0x0818, &[0x80, 0x11, 12, 0, 0x20, 0, 1, 0]);
    wr(&mut e, 0x0420, &100u16.to_le_bytes());
    assert_eq!(e.watchdog_time(), Some(Duration::from_millis(10)));
    wr(&mut e, 0x0600, &[0, 0, 0, 0, 4, 0, 0, 7, 0x00, 0x11, 0, 2, 1, 0, 0, 0]);
    wr(&mut e, 0x0610, &[4, 0, 0, 0, 12, 0, 0, 7, 0x80, 0x11, 0, 1, 1, 0, 0, 0]);
    wr(&mut e, 0x0120, &[AL_SAFEOP, 0]);
    wr(&mut e, 0x0120, &[AL_OP, 0]);
    let t0 = Instant::now();
    // not armed before the first process data
    assert_eq!(e.check_watchdog(t0 + Duration::from_secs(1)), None);
    let lrw = |e: &mut Esc, cw: u16, t: i16| {
        let mut d = [0u8; 16];
        d[0..2].copy_from_slice(&cw.to_le_bytes());
        d[2..4].copy_from_slice(&t.to_le_bytes());
        let (mut wkc, mut adp) = (0, 0);
        e.datagram(12, &mut adp, 0, 0, &mut d, &mut wkc);
        e.after_frame();
    };
    for cw in [0x06, 0x07, 0x0F, 0x0F] {
        lrw(&mut e, cw, 300);
    }
    assert_eq!(e.drive, State::OperationEnabled);
    assert_eq!(e.outputs(), (0x0F, 300));
    let last = Instant::now();
    // within the watchdog time nothing happens
    assert_eq!(e.check_watchdog(last + Duration::from_millis(9)), None);
    assert_eq!(e.al_state(), AL_OP);
    let quiet = e.check_watchdog(last + Duration::from_millis(11)).expect("expired");
    assert!(quiet > Duration::from_millis(10), "{quiet:?}");
    assert_eq!((e.al_state(), e.al_code()), (AL_SAFEOP, 0x001B));
    assert_eq!(e.drive, State::SwitchOnDisabled);
    assert_eq!(e.outputs(), (0, 0), "outputs cleared");
    // once: it does not expire again
    assert_eq!(e.check_watchdog(last + Duration::from_secs(1)), None);
    // SM2 without its watchdog bit: off
    wr(&mut e, 0x0814, &[0x24]);
    assert_eq!(e.watchdog_time(), None);
}

fn safe_op_ready(e: &mut Esc) {
    configure_mailbox(e);
    wr(e, 0x0120, &[AL_PREOP, 0]);
    wr(e, 0x0810, &[0x00, 0x11, 4, 0, 0x64, 0, 1, 0]);
    wr(e, 0x0818, &[0x80, 0x11, 12, 0, 0x20, 0, 1, 0]);
    assert_eq!(e.al_state(), AL_PREOP);
}

fn u64_at(e: &mut Esc, a: u16) -> u64 {
    u64::from_le_bytes(rd(e, a, 8).try_into().unwrap())
}

#[test]
fn the_distributed_clock_registers() {
    let mut e = esc();
    // 0x0008: DC supported, 64 bit, enhanced sync
    let f = u16::from_le_bytes(rd(&mut e, 0x0008, 2).try_into().unwrap());
    assert_eq!(f & 0x010C, 0x010C, "{f:#06x}");
    // receive times latched by a write to 0x0900 (a broadcast in practice)
    e.local_time = 5_000;
    let mut d = [0u8; 4];
    let (mut wkc, mut adp) = (0, 0);
    e.datagram(8, &mut adp, 0x0900, 0, &mut d, &mut wkc);
    assert_eq!(wkc, 1);
    assert_eq!(u64_at(&mut e, 0x0918), 5_000);
    // the system time: the local time plus the offset, 64 bit
    assert_eq!(u64_at(&mut e, 0x0910), 5_000);
    wr(&mut e, 0x0920, &(1u64 << 40).to_le_bytes());
    e.local_time = 6_000;
    assert_eq!(u64_at(&mut e, 0x0910), (1 << 40) + 6_000);
    assert_eq!(e.system_time(), (1 << 40) + 6_000);
    // the receive time and the difference are read only
    wr(&mut e, 0x0918, &[0xFF; 8]);
    assert_eq!(u64_at(&mut e, 0x0918), 5_000);
    // delay, filters: plain registers
    wr(&mut e, 0x0928, &250u32.to_le_bytes());
    assert_eq!(rd(&mut e, 0x0928, 4), 250u32.to_le_bytes());
    assert_eq!(rd(&mut e, 0x0930, 2), 0x1000u16.to_le_bytes(), "speed counter start");
    // FRMW: the reference (station 0x1001) reads its system time, the others write it
    wr(&mut e, 0x0010, &0x1001u16.to_le_bytes());
    let mut t = [0u8; 8];
    let (mut wkc, mut adp) = (0, 0x1001);
    e.datagram(14, &mut adp, 0x0910, 0, &mut t, &mut wkc);
    assert_eq!((u64::from_le_bytes(t), wkc), ((1 << 40) + 6_000, 1));
    // another's time 400 ns ahead of this clock (delay 250 included): difference +400
    let mut t = ((1u64 << 40) + 6_000 - 250 + 400).to_le_bytes();
    let (mut wkc, mut adp) = (0, 0x1000);
    e.datagram(14, &mut adp, 0x0910, 0, &mut t, &mut wkc);
    assert_eq!(wkc, 1);
    assert_eq!(e.system_time_difference(), 400);
    assert_eq!(
        rd(&mut e, 0x092C, 4),
        (0x8000_0000u32 | 400).to_le_bytes(),
        "sign and magnitude"
    );
    assert_eq!(
        e.system_time(),
        (1 << 40) + 6_000,
        "a received time does not set the clock"
    );
    let mut t = ((1u64 << 40) + 6_000 - 250 - 30).to_le_bytes();
    e.datagram(14, &mut adp, 0x0910, 0, &mut t, &mut wkc);
    assert_eq!(e.system_time_difference(), -30);
    wr(&mut e, 0x092C, &[0; 4]);
    assert_eq!(e.system_time_difference(), -30, "read only");
}

#[test]
fn sync0_at_another_period_or_missing_when_required_is_refused_at_safe_op() {
    let sync0 = |e: &mut Esc, act: u8, cycle: u32| {
        wr(e, 0x0981, &[0]);
        wr(e, 0x0990, &123_000u64.to_le_bytes());
        wr(e, 0x09A0, &cycle.to_le_bytes());
        wr(e, 0x0981, &[act]);
    };
    // the drive's period is 1 ms (the default): 2 ms is refused with 0x0036
    let mut e = esc();
    safe_op_ready(&mut e);
    sync0(&mut e, 0x03, 2_000_000);
    assert_eq!(
        e.sync0(),
        Sync0 {
            active: true,
            cycle_ns: 2_000_000,
            start_ns: 123_000
        }
    );
    wr(&mut e, 0x0120, &[AL_SAFEOP, 0]);
    assert_eq!((e.al_state(), e.al_code()), (AL_PREOP, 0x0036));
    assert_ne!(rd(&mut e, 0x0130, 1)[0] & 0x10, 0, "error flag");
    // its period: accepted
    sync0(&mut e, 0x03, 1_000_000);
    wr(&mut e, 0x0120, &[AL_SAFEOP | 0x10, 0]);
    assert_eq!((e.al_state(), e.al_code()), (AL_SAFEOP, 0));
    // not required: SAFE-OP without SYNC0 too
    let mut e = esc();
    safe_op_ready(&mut e);
    wr(&mut e, 0x0120, &[AL_SAFEOP, 0]);
    assert_eq!((e.al_state(), e.al_code()), (AL_SAFEOP, 0));
    // required: without SYNC0 (or cyclic operation alone) refused with 0x0030
    let mut e = esc();
    e.set_dc(DcConfig {
        required: true,
        period_ns: 100_000,
        ..DcConfig::default()
    });
    safe_op_ready(&mut e);
    wr(&mut e, 0x0120, &[AL_SAFEOP, 0]);
    assert_eq!((e.al_state(), e.al_code()), (AL_PREOP, 0x0030));
    sync0(&mut e, 0x01, 100_000);
    wr(&mut e, 0x0120, &[AL_SAFEOP | 0x10, 0]);
    assert_eq!((e.al_state(), e.al_code()), (AL_PREOP, 0x0030));
    sync0(&mut e, 0x03, 100_000);
    wr(&mut e, 0x0120, &[AL_SAFEOP | 0x10, 0]);
    assert_eq!((e.al_state(), e.al_code()), (AL_SAFEOP, 0));
}

#[test]
fn an_esc_without_a_distributed_clock_has_no_dc_registers() {
    let mut e = esc();
    e.set_dc(DcConfig {
        supported: false,
        ..DcConfig::default()
    });
    assert_eq!(rd(&mut e, 0x0008, 2)[0] & 0x0C, 0);
    e.local_time = 7_000;
    // reads and writes of 0x0900-0x09AF do not count the working counter
    for (cmd, a) in [(1u8, 0x0910u16), (2, 0x0900), (2, 0x0981)] {
        let mut d = [0u8; 8];
        let (mut wkc, mut adp) = (0, 0);
        e.datagram(cmd, &mut adp, a, 0, &mut d, &mut wkc);
        assert_eq!(wkc, 0, "{cmd} {a:#06x}");
        assert_eq!(d, [0; 8]);
    }
    // SYNC0 cannot be configured, and SAFE-OP is not refused for it
    safe_op_ready(&mut e);
    wr(&mut e, 0x0120, &[AL_SAFEOP, 0]);
    assert_eq!((e.al_state(), e.al_code()), (AL_SAFEOP, 0));
}
