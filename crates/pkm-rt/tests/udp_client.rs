//! The UDP client against a fake plant on a loopback socket: malformed, foreign, duplicated,
//! out-of-order, stale and non-finite measurements are rejected and counted, never returned.

use std::net::UdpSocket;
use std::thread;
use std::time::Duration;

use nalgebra::Vector4;
use pkm_rt::protocol::{
    decode_command, encode_measurement, MeasurementMsg, CMD_START, CMD_STOP, MAX_DATAGRAM, MEAS_RESET, MEAS_STALE,
};
use pkm_rt::{Command, RobotError, RobotInterface, UdpClient, UdpClientConfig};

fn meas(session: u32, seq: u32, ack: u32, tick: u64, flags: u8) -> Vec<u8> {
    let m = MeasurementMsg::<4> {
        flags,
        session,
        seq,
        timestamp_ns: 0,
        ack,
        tick,
        q: Vector4::new(0.1, 0.2, 0.3, 0.4),
        qd: Vector4::zeros(),
    };
    let mut b = [0u8; MAX_DATAGRAM];
    let n = encode_measurement(&m, &mut b);
    b[..n].to_vec()
}

fn cmd(cycle: u64) -> Command<4> {
    Command {
        cycle,
        torque: Vector4::repeat(0.5),
        ack_tick: 0,
        safe: false,
    }
}

#[test]
fn client_rejects_and_counts_bad_measurements() {
    let plant = UdpSocket::bind("127.0.0.1:0").unwrap();
    plant.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let addr = plant.local_addr().unwrap();
    let mut client = UdpClient::<4>::connect(
        &addr.to_string(),
        UdpClientConfig {
            reply_wait_ns: 0,
            stale_after: 3,
            spin_ns: 0,
            lockstep: false,
        },
    )
    .unwrap();

    let fake = thread::spawn(move || {
        let mut buf = [0u8; 512];
        let (n, from) = plant.recv_from(&mut buf).unwrap();
        let start = decode_command::<4>(&buf[..n]).unwrap();
        assert_eq!(start.flags & CMD_START, CMD_START);
        let s = start.session;
        let good = meas(s, 0, start.seq, 0, MEAS_RESET);
        let mut bad_magic = good.clone();
        bad_magic[0] = b'X';
        let mut bad_version = good.clone();
        bad_version[4] = 9;
        let bad_length = good[..good.len() - 1].to_vec();
        let mut bad_crc = good.clone();
        bad_crc[50] ^= 1;
        let three = {
            let m = MeasurementMsg::<3> {
                flags: MEAS_RESET,
                session: s,
                seq: 0,
                timestamp_ns: 0,
                ack: start.seq,
                tick: 0,
                q: nalgebra::Vector3::zeros(),
                qd: nalgebra::Vector3::zeros(),
            };
            let mut b = [0u8; MAX_DATAGRAM];
            let n = encode_measurement(&m, &mut b);
            b[..n].to_vec()
        };
        let foreign = meas(s.wrapping_add(1), 0, start.seq, 0, MEAS_RESET);
        for d in [&bad_magic, &bad_version, &bad_length, &bad_crc, &three, &foreign, &good] {
            plant.send_to(d, from).unwrap();
        }
        // six commands, then crafted answers
        let mut last = 0;
        for _ in 0..6 {
            let (n, _) = plant.recv_from(&mut buf).unwrap();
            last = decode_command::<4>(&buf[..n]).unwrap().seq;
        }
        let nan = {
            let mut m = MeasurementMsg::<4> {
                flags: 0,
                session: s,
                seq: 3,
                timestamp_ns: 0,
                ack: last,
                tick: 9,
                q: Vector4::zeros(),
                qd: Vector4::zeros(),
            };
            m.q[1] = f64::NAN;
            let mut b = [0u8; MAX_DATAGRAM];
            let n = encode_measurement(&m, &mut b);
            b[..n].to_vec()
        };
        for d in [
            meas(s, 1, last, 1, 0),          // accepted
            meas(s, 1, last, 1, 0),          // duplicate
            meas(s, 0, last, 1, 0),          // out of order
            meas(s, 2, last - 4, 2, 0),      // answers a command 4 > 3 commands old: stale
            nan,                             // non-finite
            meas(s, 4, last, 3, 0),          // accepted, newest
            meas(s, 5, last, 3, MEAS_STALE), // accepted: says the command was not applied
        ] {
            plant.send_to(&d, from).unwrap();
        }
        let (n, _) = plant.recv_from(&mut buf).unwrap();
        let stop = decode_command::<4>(&buf[..n]).unwrap();
        assert_eq!(stop.flags & CMD_STOP, CMD_STOP);
    });

    let m0 = client.start(Duration::from_secs(3)).unwrap();
    assert_eq!(m0.tick, 0);
    assert_eq!(m0.state.q, Vector4::new(0.1, 0.2, 0.3, 0.4));
    let st = client.link_stats().unwrap();
    let r = st.rejected;
    assert_eq!(
        (
            r.bad_magic,
            r.bad_version,
            r.bad_length,
            r.bad_checksum,
            r.bad_joints,
            r.wrong_session
        ),
        (1, 1, 1, 1, 1, 1),
        "{r:?}"
    );

    for k in 1..=6 {
        client.write(&cmd(k)).unwrap();
    }
    // wait for the crafted answers, then read: only the newest accepted one comes out
    let mut got = None;
    for _ in 0..200 {
        thread::sleep(Duration::from_millis(5));
        if let Some(m) = client.read(7).unwrap() {
            got = Some(m);
        }
        let st = client.link_stats().unwrap();
        if st.received >= 14 {
            break;
        }
    }
    if let Some(m) = client.read(8).unwrap() {
        got = Some(m);
    }
    let m = got.expect("a measurement");
    assert_eq!(m.tick, 3);
    let st = client.link_stats().unwrap();
    let r = st.rejected;
    assert_eq!(st.received, 14, "{st:?}");
    assert_eq!(st.accepted, 4, "{st:?}");
    assert_eq!(st.stale_commands, 1, "the STALE flag is seen in-band");
    assert_eq!(
        (r.duplicate, r.out_of_order, r.stale, r.non_finite),
        (1, 1, 1, 1),
        "{r:?}"
    );
    assert_eq!(r.malformed(), 6);
    client.stop(&cmd(9)).unwrap();
    fake.join().unwrap();
}

#[test]
fn no_plant_means_a_clear_error() {
    // a bound socket that never answers
    let silent = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut client = UdpClient::<4>::connect(
        &silent.local_addr().unwrap().to_string(),
        UdpClientConfig::for_period(100_000),
    )
    .unwrap();
    let e = client.start(Duration::from_millis(200)).unwrap_err();
    assert!(matches!(e, RobotError::NoAnswer { joints: 4, .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains("no answer from the plant"), "{msg}");
    assert!(msg.contains("pkm plant serve"), "{msg}");
}

/// In lockstep a command that is not answered is an error of the write, at once: never a
/// retry, never a silent hold.
#[test]
fn lockstep_write_without_an_answer_fails() {
    let plant = UdpSocket::bind("127.0.0.1:0").unwrap();
    plant.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let addr = plant.local_addr().unwrap();
    let mut client = UdpClient::<4>::connect(&addr.to_string(), UdpClientConfig::lockstep(100_000_000)).unwrap();
    let fake = thread::spawn(move || {
        let mut buf = [0u8; 512];
        let (n, from) = plant.recv_from(&mut buf).unwrap();
        let start = decode_command::<4>(&buf[..n]).unwrap();
        plant
            .send_to(&meas(start.session, 0, start.seq, 0, MEAS_RESET), from)
            .unwrap();
        // the first command is received and never answered
        let (n, _) = plant.recv_from(&mut buf).unwrap();
        decode_command::<4>(&buf[..n]).unwrap().seq
    });
    client.start(Duration::from_secs(3)).unwrap();
    let e = client.write(&cmd(0)).unwrap_err();
    let seq = fake.join().unwrap();
    assert_eq!(e, RobotError::NoReply { seq, waited_ms: 100 });
    assert_eq!(client.link_stats().unwrap().late_replies, 1);
}

#[test]
fn an_unresolvable_address_is_a_link_error_in_words() {
    let e = UdpClient::<4>::connect("127.0.0.1", UdpClientConfig::for_period(100_000))
        .err()
        .expect("no port: not an address");
    assert!(
        matches!(
            e,
            RobotError::Link {
                op: pkm_rt::LinkOp::Resolve,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().starts_with("cannot resolve the plant's address"), "{e}");
    let e = UdpClient::<4>::connect_checked(
        "127.0.0.1:1",
        UdpClientConfig {
            reply_wait_ns: 0,
            ..UdpClientConfig::lockstep(1)
        },
    )
    .err()
    .expect("lockstep without a timeout");
    assert_eq!(e.field, "reply_wait_ns");
}
