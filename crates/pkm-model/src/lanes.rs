//! Four `f64` lanes, one per leg: the number type of the legs' SIMD code (`leg.rs`,
//! [`crate::PoseGeometry`], the task-space plant).
//!
//! Every operation is written lane by lane on a 32-byte aligned `[f64; 4]`, so that the
//! compiler's vectorizer chooses the instructions for the code it is inlined into: two SSE2
//! operations of two lanes in baseline x86-64 code, one AVX operation of four lanes in code
//! compiled for AVX2 (the simulator's plant period, `pkm_sim::SimRobot::advance`, where the
//! processor has it). Each lane is one correctly rounded IEEE operation either way — no
//! multiply and add are ever fused — so both give the same bits. The one function that is not
//! a lane-by-lane operation, [`F64x4::atan2`], is `wide`'s vectorized `atan2`.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// Four `f64` lanes (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct F64x4(pub [f64; 4]);

impl F64x4 {
    /// Every lane 0.
    pub const ZERO: Self = Self([0.0; 4]);
    /// Every lane 1.
    pub const ONE: Self = Self([1.0; 4]);

    /// The lanes `a`.
    #[inline(always)]
    pub const fn new(a: [f64; 4]) -> Self {
        Self(a)
    }

    /// `v` in every lane.
    #[inline(always)]
    pub const fn splat(v: f64) -> Self {
        Self([v; 4])
    }

    /// The lanes as an array.
    #[inline(always)]
    pub const fn to_array(self) -> [f64; 4] {
        self.0
    }

    /// `f` of every lane.
    #[inline(always)]
    pub fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Self([f(self.0[0]), f(self.0[1]), f(self.0[2]), f(self.0[3])])
    }

    /// Correctly rounded square root of every lane.
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }

    /// `atan2(self, x)` of every lane, by `wide`'s vectorized `atan2` (within 2 ulp of libm's).
    #[inline]
    pub fn atan2(self, x: Self) -> Self {
        Self(wide::f64x4::new(self.0).atan2(wide::f64x4::new(x.0)).to_array())
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for F64x4 {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                let (a, b) = (self.0, o.0);
                Self([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
    };
}

lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl Neg for F64x4 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|v| -v)
    }
}

#[cfg(test)]
mod tests {
    use super::F64x4;

    #[test]
    fn lanes_are_the_scalar_operations_and_atan2_is_wide_s() {
        let a = [0.3, -1.7, 2.0e-300, 5.5e10];
        let b = [-0.9, 0.25, 3.0, -7.0e-3];
        let (x, y) = (F64x4::new(a), F64x4::new(b));
        for i in 0..4 {
            assert_eq!((x + y).0[i].to_bits(), (a[i] + b[i]).to_bits());
            assert_eq!((x - y).0[i].to_bits(), (a[i] - b[i]).to_bits());
            assert_eq!((x * y).0[i].to_bits(), (a[i] * b[i]).to_bits());
            assert_eq!((x / y).0[i].to_bits(), (a[i] / b[i]).to_bits());
            assert_eq!((-x).0[i].to_bits(), (-a[i]).to_bits());
            assert_eq!(x.map(f64::abs).sqrt().0[i].to_bits(), a[i].abs().sqrt().to_bits());
        }
        let w = wide::f64x4::new(b).atan2(wide::f64x4::new(a)).to_array();
        assert_eq!(y.atan2(x).to_array(), w);
        assert_eq!(std::mem::align_of::<F64x4>(), 32);
    }
}
