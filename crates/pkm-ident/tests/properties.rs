//! Properties over random inputs: the least squares give back any exact solution whatever
//! the weights, the prior and the columns' scales; the zero-phase filter scales any sine by
//! `|H|²` without shifting it.

use nalgebra::{DMatrix, DVector};
use pkm_ident::filter::Butterworth;
use pkm_ident::lsq::solve;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn exact_solutions_are_recovered(
        seed in 0u64..1_000_000,
        p in 1usize..8,
        extra in 0usize..40,
        log_scales in proptest::collection::vec(-4.0f64..4.0, 8),
    ) {
        let m = p + 2 + extra;
        // a deterministic pseudo-random matrix with columns over eight orders of magnitude
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let a = DMatrix::from_fn(m, p, |_, j| next() * 10f64.powf(log_scales[j]));
        let x = DVector::from_fn(p, |_, _| next() * 3.0);
        let w = DVector::from_fn(m, |_, _| 0.1 + next().abs());
        let prior = DVector::from_fn(p, |_, _| next());
        let b = &a * &x;
        let sol = solve(&a, &b, &w, &prior, 1e-10).unwrap();
        // only compare when the random matrix is comfortably full rank
        prop_assume!(sol.condition_number < 1e6);
        for j in 0..p {
            let scale = 10f64.powf(-log_scales[j]);
            prop_assert!((sol.x[j] - x[j]).abs() < 1e-7 * scale.max(1.0) * (1.0 + x[j].abs()),
                "x[{}] = {} vs {}", j, sol.x[j], x[j]);
        }
        prop_assert!(sol.null_directions.is_empty());
    }

    #[test]
    fn filtfilt_scales_a_sine_by_the_squared_gain_without_lag(
        order in 1usize..7,
        cutoff in 5.0f64..100.0,
        ratio in 0.05f64..2.0,
        phase in 0.0f64..6.3,
    ) {
        let rate = 1000.0;
        let f = cutoff * ratio;
        let filt = Butterworth::lowpass(order, cutoff, rate).unwrap();
        let n = 6000;
        let x: Vec<f64> = (0..n).map(|k| (2.0 * std::f64::consts::PI * f * k as f64 / rate + phase).sin()).collect();
        let y = filt.filtfilt(&x);
        let g = filt.gain(f, rate).powi(2);
        for k in (2000..4000).step_by(7) {
            prop_assert!((y[k] - g * x[k]).abs() < 1e-6, "k {}: {} vs {}", k, y[k], g * x[k]);
        }
    }
}
