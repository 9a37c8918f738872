//! The loopback round-trip floor of this machine: two threads, pinned to different CPUs at
//! SCHED_FIFO (as `pkm rt` and `pkm plant serve` set themselves up), echo a datagram of the
//! protocol's size back and forth, both busy-polling their sockets (no sleeping, no
//! controller, no plant). What `pkm rt` and `pkm plant serve` add to a round
//! trip is measured against this.
//!
//! `cargo run --release -p pkm-rt --example udp_floor [EXCHANGES]` (default 200 000).

use std::net::UdpSocket;

use pkm_rt::protocol::{command_len, measurement_len};
use pkm_rt::LogHistogram;

fn busy_recv(sock: &UdpSocket, buf: &mut [u8]) -> usize {
    loop {
        match sock.recv(buf) {
            Ok(n) => return n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::hint::spin_loop(),
            Err(e) => panic!("recv: {e}"),
        }
    }
}

fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("EXCHANGES: a whole number"))
        .unwrap_or(200_000);
    let a = UdpSocket::bind("127.0.0.1:0").unwrap();
    let b = UdpSocket::bind("127.0.0.1:0").unwrap();
    a.connect(b.local_addr().unwrap()).unwrap();
    b.connect(a.local_addr().unwrap()).unwrap();
    a.set_nonblocking(true).unwrap();
    b.set_nonblocking(true).unwrap();
    let cpus = pkm_rt::rt_setup::environment().cpus;
    let (ca, cb) = (cpus.first().copied(), cpus.last().copied());
    let echo = std::thread::spawn(move || {
        if let Some(c) = cb {
            pkm_rt::rt_setup::apply(&pkm_rt::RtRequest {
                cpu: Some(c),
                fifo_priority: Some(80),
                ..pkm_rt::RtRequest::none()
            });
        }
        let mut buf = [0u8; 512];
        let reply = vec![0u8; measurement_len(4)];
        for _ in 0..n {
            busy_recv(&b, &mut buf);
            b.send(&reply).unwrap();
        }
    });
    if let Some(c) = ca {
        pkm_rt::rt_setup::apply(&pkm_rt::RtRequest {
            cpu: Some(c),
            fifo_priority: Some(80),
            ..pkm_rt::RtRequest::none()
        });
    }
    let cmd = vec![0u8; command_len(4)];
    let mut buf = [0u8; 512];
    let mut h = LogHistogram::new();
    let t0 = pkm_rt::monotonic_ns();
    for _ in 0..n {
        let t = pkm_rt::monotonic_ns();
        a.send(&cmd).unwrap();
        busy_recv(&a, &mut buf);
        h.record(pkm_rt::monotonic_ns() - t);
    }
    let total = pkm_rt::monotonic_ns() - t0;
    echo.join().unwrap();
    let s = h.summary();
    println!(
        "loopback UDP round trip, busy-polling SCHED_FIFO threads on CPUs {ca:?}/{cb:?}, {n} exchanges of {} + {} bytes: {}; {:.2} µs per exchange",
        command_len(4),
        measurement_len(4),
        s.line(),
        total as f64 / n as f64 / 1e3
    );
}
