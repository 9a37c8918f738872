//! Unit tests of the plant server.

use super::*;

#[test]
fn the_plant_learns_the_controllers_cadence() {
    let period = 100_000; // 10 kHz plant
    let mut p = PhaseTracker::default();
    assert_eq!(p.cadence(), 1, "before two commands: every period");
    p.note_command(5_000, period);
    assert_eq!(p.cadence(), 1);
    // a 1 kHz controller, with ±30 µs of jitter: every 10 periods
    for (i, jitter) in [30_000i64, -30_000, 10_000, 0].iter().enumerate() {
        p.note_command((5_000 + (i as i64 + 1) * 1_000_000 + jitter) as u64, period);
    }
    assert_eq!(p.cadence(), 9, "the smallest interval, rounded: 0.94 ms = 9 periods");
    // a controller at the plant's rate, and two commands in one period (a catch-up)
    let mut q = PhaseTracker::default();
    for t in [0u64, 100_000, 200_000, 230_000, 300_000] {
        q.note_command(t, period);
    }
    assert_eq!(q.cadence(), 1, "never less than one period");
}

#[test]
fn bad_settings_are_rejected_by_name() {
    let good = ServerConfig::default();
    assert!(good.validate().is_ok());
    let cases: Vec<(ServerConfig, &str)> = vec![
        (
            ServerConfig {
                rate_hz: 0,
                ..good.clone()
            },
            "rate_hz",
        ),
        (
            ServerConfig {
                command_timeout_ns: 0,
                ..good.clone()
            },
            "command_timeout_ns",
        ),
        (
            ServerConfig {
                stale_ns: 0,
                ..good.clone()
            },
            "stale_ns",
        ),
        (
            ServerConfig {
                brake: BrakeMode::Damping { gain: -2.0 },
                ..good.clone()
            },
            "brake.gain",
        ),
        (
            ServerConfig {
                delay_every: 3,
                delay_ns: 0,
                ..good.clone()
            },
            "delay_ns",
        ),
        (
            ServerConfig {
                max_run_s: Some(f64::NAN),
                ..good.clone()
            },
            "max_run_s",
        ),
        (
            ServerConfig {
                wait: WaitMode::Spin { margin_ns: 0 },
                ..good.clone()
            },
            "wait",
        ),
    ];
    for (cfg, field) in cases {
        assert_eq!(cfg.validate().unwrap_err().field, field);
    }
}
