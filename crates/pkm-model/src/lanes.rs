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

/// A comparison of four lanes, kept as a vector comparison's result (all bits set in a lane
/// where it holds): SSE2 comparisons on x86-64 (VEX-encoded in the AVX2 plant period), so that
/// checking every leg costs a few instructions and no branch per lane; lane by lane elsewhere.
#[derive(Clone, Copy, Debug)]
pub struct Mask4(MaskRepr);

#[cfg(target_arch = "x86_64")]
type MaskRepr = [std::arch::x86_64::__m128d; 2];
#[cfg(not(target_arch = "x86_64"))]
type MaskRepr = [bool; 4];

// SAFETY (every `unsafe` block of this module): the intrinsics are SSE2, which every x86-64
// processor has (it is part of the baseline target); they compute on values, no pointer is read.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod sse2 {
    use std::arch::x86_64::*;

    #[inline(always)]
    pub fn halves(a: [f64; 4]) -> [__m128d; 2] {
        unsafe { [_mm_set_pd(a[1], a[0]), _mm_set_pd(a[3], a[2])] }
    }
    #[inline(always)]
    pub fn and(a: [__m128d; 2], b: [__m128d; 2]) -> [__m128d; 2] {
        unsafe { [_mm_and_pd(a[0], b[0]), _mm_and_pd(a[1], b[1])] }
    }
    #[inline(always)]
    pub fn all(m: [__m128d; 2]) -> bool {
        unsafe { _mm_movemask_pd(_mm_and_pd(m[0], m[1])) == 0b11 }
    }
    macro_rules! cmp {
        ($($f:ident = $sse:ident),*) => {
            $(
                #[inline(always)]
                pub fn $f(a: [f64; 4], b: [f64; 4]) -> [__m128d; 2] {
                    let (a, b) = (halves(a), halves(b));
                    unsafe { [$sse(a[0], b[0]), $sse(a[1], b[1])] }
                }
            )*
        };
    }
    cmp!(
        le = _mm_cmple_pd,
        lt = _mm_cmplt_pd,
        gt = _mm_cmpgt_pd,
        ne = _mm_cmpneq_pd
    );
}

impl Mask4 {
    /// Whether the comparison holds in every lane.
    #[inline(always)]
    pub fn all(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        return sse2::all(self.0);
        #[cfg(not(target_arch = "x86_64"))]
        return self.0.iter().all(|&b| b);
    }
}

impl std::ops::BitAnd for Mask4 {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        #[cfg(target_arch = "x86_64")]
        return Self(sse2::and(self.0, o.0));
        #[cfg(not(target_arch = "x86_64"))]
        return Self(std::array::from_fn(|i| self.0[i] & o.0[i]));
    }
}

macro_rules! lane_cmp {
    ($(#[$doc:meta])* $f:ident, $op:tt) => {
        $(#[$doc])*
        #[inline(always)]
        pub fn $f(self, o: Self) -> Mask4 {
            #[cfg(target_arch = "x86_64")]
            {
                Mask4(sse2::$f(self.0, o.0))
            }
            #[cfg(not(target_arch = "x86_64"))]
            {
                let (a, b) = (self.0, o.0);
                Mask4([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
    };
}

impl F64x4 {
    lane_cmp!(
        /// `self ≤ o` in each lane (false where either is NaN).
        le, <=
    );
    lane_cmp!(
        /// `self < o` in each lane (false where either is NaN).
        lt, <
    );
    lane_cmp!(
        /// `self > o` in each lane (false where either is NaN).
        gt, >
    );
    lane_cmp!(
        /// `self ≠ o` in each lane (true where either is NaN).
        ne, !=
    );

    /// `|v|` of every lane (the sign bit cleared).
    #[inline(always)]
    pub fn abs(self) -> Self {
        self.map(f64::abs)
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
        // the comparisons are the scalar ones, lane by lane, NaN included
        let nan = f64::NAN;
        let u = F64x4::new([1.0, nan, -0.0, f64::INFINITY]);
        let v = F64x4::new([1.0, 2.0, 0.0, f64::INFINITY]);
        type Pair = (fn(F64x4, F64x4) -> super::Mask4, fn(f64, f64) -> bool);
        let cases: [Pair; 4] = [
            (F64x4::le, |p, q| p <= q),
            (F64x4::lt, |p, q| p < q),
            (F64x4::gt, |p, q| p > q),
            (F64x4::ne, |p, q| p != q),
        ];
        for (vector, scalar) in cases {
            for (p, q) in [(x, y), (y, x), (u, v), (v, u), (u, u), (x, x)] {
                let want = (0..4).all(|i| scalar(p.0[i], q.0[i]));
                assert_eq!(vector(p, q).all(), want, "{p:?} {q:?}");
                // one lane at a time: every other lane made true
                for i in 0..4 {
                    let (mut pp, mut qq) = (F64x4::splat(0.0), F64x4::splat(0.0));
                    pp.0[i] = p.0[i];
                    qq.0[i] = q.0[i];
                    let others = (0..4).filter(|&j| j != i).all(|j| scalar(pp.0[j], qq.0[j]));
                    assert_eq!(vector(pp, qq).all(), others && scalar(p.0[i], q.0[i]), "lane {i}");
                }
            }
        }
        let (t, f) = (x.le(x), x.lt(x));
        assert!(t.all() && !f.all() && !(t & f).all() && (t & t).all());
        assert_eq!(u.abs().0[2].to_bits(), 0.0f64.to_bits());
        let w = wide::f64x4::new(b).atan2(wide::f64x4::new(a)).to_array();
        assert_eq!(y.atan2(x).to_array(), w);
        assert_eq!(std::mem::align_of::<F64x4>(), 32);
    }
}
