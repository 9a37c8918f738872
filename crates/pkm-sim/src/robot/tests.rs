//! Tests of the simulated robot's private parts.

use super::round_half_away;

/// The dispatched period (AVX2 where the processor has it) gives the baseline code's
/// state to the last bit over a moving run with friction and quantized sensors.
#[test]
fn dispatched_period_is_bit_identical_to_the_baseline() {
    use super::*;
    use pkm_model::{PlantConfig, Robot, RobotDescription};
    let r = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let home = r.home;
    let q0 = r.ik(&home).unwrap();
    let plant = Plant::new(&r, &PlantConfig::default()).unwrap();
    let mut a = SimRobot::new(
        plant,
        None,
        q0,
        home,
        1e-4,
        SensorConfig::default(),
        ActuatorConfig::default(),
        IntegratorConfig::default(),
        &DisturbanceConfig::default(),
        3,
    )
    .unwrap();
    let mut b = a.clone();
    eprintln!("plant period compiled for AVX2: {}", avx2_period());
    let mut moved = 0.0f64;
    for k in 0..4000 {
        let t = k as f64 * 1e-4;
        let tau = Vector::<4>::from_fn(|i, _| 1.5 * (7.0 * t + i as f64).sin() + 0.3 * (i as f64 - 1.5));
        a.command(&tau);
        b.command(&tau);
        let ra = a.advance_period(t);
        let rb = b.advance(t);
        assert_eq!(ra.is_ok(), rb.is_ok(), "k = {k}");
        for (va, vb) in
            a.x.iter()
                .chain(a.xd.iter())
                .chain(a.q.iter())
                .chain(a.qd.iter())
                .zip(b.x.iter().chain(b.xd.iter()).chain(b.q.iter()).chain(b.qd.iter()))
        {
            assert_eq!(va.to_bits(), vb.to_bits(), "k = {k}: {va:e} against {vb:e}");
        }
        moved = moved.max((a.x - home).norm());
    }
    assert!(moved > 1e-3, "the plate moved {moved} m only");
}

#[test]
fn round_half_away_is_f64_round_bit_for_bit() {
    let mut cases = vec![
        0.0,
        -0.0,
        0.5,
        -0.5,
        1.5,
        -1.5,
        2.5,
        -2.5,
        0.49999999999999994,
        -0.49999999999999994,
        4_503_599_627_370_495.5,
        -4_503_599_627_370_495.5,
        // ties just below 2⁵² (both parities), and the neighbours of ½ and 1½
        2_251_799_813_685_248.5,
        -2_251_799_813_685_249.5,
        4_503_599_627_370_494.5,
        0.500_000_000_000_000_1,
        1.499_999_999_999_999_8,
        -1.500_000_000_000_000_2,
        4_503_599_627_370_496.0,
        9.007_199_254_740_993e15,
        1e300,
        -1e300,
        f64::MIN_POSITIVE,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
    ];
    let mut y = -1.3e6;
    while y < 1.3e6 {
        cases.push(y);
        y += 0.173;
    }
    let mut y = 1e-3;
    while y < 1e17 {
        cases.push(y);
        cases.push(-y);
        cases.push(y.floor() + 0.5);
        cases.push(-(y.floor() + 0.5));
        y *= 1.01;
    }
    for y in cases {
        assert_eq!(round_half_away(y).to_bits(), y.round().to_bits(), "y = {y:e}");
    }
}
