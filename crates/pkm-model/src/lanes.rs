//! Four `f64` lanes, one per leg: the number type of the legs' SIMD code (`leg.rs`,
//! [`crate::PoseGeometry`], the task-space plant).
//!
//! Every operation is written lane by lane on a 32-byte aligned `[f64; 4]`, so that the
//! compiler's vectorizer chooses the instructions for the code it is inlined into: two SSE2
//! operations of two lanes in baseline x86-64 code, one AVX operation of four lanes in code
//! compiled for AVX2 (the simulator's plant period, `pkm_sim::SimRobot::advance`, where the
//! processor has it). Each lane is one correctly rounded IEEE operation either way — no
//! multiply and add are ever fused — so both give the same bits. The two transcendental
//! functions the plant needs, [`F64x4::tanh`] and [`F64x4::atan2`], are written in the same
//! lane operations (no libm call), so they inline too.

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

    /// `tanh` of every lane, by lane operations only (no libm call, no fused operation), so
    /// the same bits on every machine and in both codes of the plant period.
    ///
    /// `tanh|x| = −t / (t + 2)` with `t = expm1(−2|x|)`, the sign put back; `|x|` is clamped
    /// at 19.1, where `tanh` rounds to 1 (so ±1 exactly beyond it); NaN stays NaN. `expm1(y)`
    /// for `y ≤ 0`: `y = k ln 2 + r` (`k` the nearest integer, `ln 2` split in a high part
    /// whose products by `k` are exact and a low part), `expm1(r)` by its Taylor series to
    /// `r¹³` (`|r| ≤ ln 2 / 2`: the remainder is below 0.05 units in the last place),
    /// evaluated by Estrin's scheme (a short dependency chain: the plant's stages wait on it),
    /// then `2ᵏ expm1(r) + (2ᵏ − 1)`. Within 3 units in the last place of libm's `tanh` (the tests
    /// sweep it); libm's own result depends on the machine (glibc picks an FMA build of its
    /// `expm1` where the processor has FMA).
    #[inline(always)]
    pub fn tanh(self) -> Self {
        const SIGN: u64 = 1 << 63;
        const INV_LN2: f64 = std::f64::consts::LOG2_E;
        // ln 2 = LN2_HI + LN2_LO, LN2_HI with its 21 low bits zero (k LN2_HI exact for |k| < 2²⁰)
        const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
        const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
        // 1.5 · 2⁵²: adding it rounds to an integer, held in the low bits of the sum
        const ROUND: f64 = 6_755_399_441_055_744.0;
        const C: [f64; 12] = {
            let mut c = [0.0; 12];
            let mut f = 1.0;
            let mut n = 2;
            while n <= 13 {
                f *= n as f64;
                c[n - 2] = 1.0 / f;
                n += 1;
            }
            c
        };
        let bits = |v: Self| v.0.map(f64::to_bits);
        let from = |b: [u64; 4]| Self(b.map(f64::from_bits));
        let sp = Self::splat;
        let a = self.abs();
        // clamp |x| at 19.1 (NaN, which compares false, stays)
        let a = Self(a.0.map(|v| if v > 19.1 { 19.1 } else { v }));
        let y = sp(-2.0) * a;
        let kr = y * sp(INV_LN2) + sp(ROUND);
        let k = kr - sp(ROUND);
        let r = (y - k * sp(LN2_HI)) - k * sp(LN2_LO);
        // 2ᵏ from the integer in kr's low bits (k ≥ −56 here: a normal number)
        let (kb, rb) = (bits(kr), ROUND.to_bits());
        let scale = from([0, 1, 2, 3].map(|i| kb[i].wrapping_sub(rb).wrapping_add(1023) << 52));
        // s = Σ C[i] rⁱ by Estrin's scheme (pairs, then r², r⁴): a chain of six operations
        // where Horner's has twenty-two
        let (r2, pair) = (r * r, |i: usize| sp(C[i]) + r * sp(C[i + 1]));
        let r4 = r2 * r2;
        let (q0, q1, q2) = (pair(0) + r2 * pair(2), pair(4) + r2 * pair(6), pair(8) + r2 * pair(10));
        let s = q0 + r4 * (q1 + r4 * q2);
        let p = r + r2 * s;
        let t = scale * p + (scale - Self::ONE);
        let th = -t / (t + sp(2.0));
        let (tb, xb) = (bits(th), bits(self));
        from([0, 1, 2, 3].map(|i| (tb[i] & !SIGN) | (xb[i] & SIGN)))
    }

    /// `f` of every lane index.
    #[inline(always)]
    fn by_lane(f: impl Fn(usize) -> f64) -> Self {
        Self([f(0), f(1), f(2), f(3)])
    }

    /// `atan2(self, x)` of every lane, `(−π, π]`, by lane operations only (no call, no fused
    /// operation), so that it inlines into the plant period's AVX2 code.
    ///
    /// The classic vector form of Cephes' `atan` (S. L. Moshier's rational approximation of
    /// degree 4/5 in `z²` on `|z| ≤ 0.66`): `|y|, |x|` ordered so that `t = min/max ∈ [0, 1]`
    /// (then `atan2 = π/2 − atan t` where `|y| > |x|`), `t` reduced to `z = t` below 0.66,
    /// `z = (t − 1)/(t + 1)` (plus `π/4`) up to `1 + √2` and `z = −1/t` (plus `π/2`) above,
    /// the quadrant put back from the signs of `x` and `y`. Each operation and its order are the
    /// ones of `wide`'s `f64x4::atan2` in its baseline (SSE2, unfused) build, so the two give the
    /// same bits but for the sign of a zero result (`wide` gives +0 for `atan2(−0, x > 0)`, this
    /// one C's −0), and within 1 unit in the last place of libm's `atan2` over the tests' sweep
    /// (asserted ≤ 2). `atan2(±0, ±0)`, the infinities and NaN follow C's `atan2`.
    #[inline(always)]
    pub fn atan2(self, x: Self) -> Self {
        use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, SQRT_2};
        // π/2 − fl(π/2): the bits that the reduced ranges' offsets lack
        const MORE_BITS: f64 = 6.123233995736766e-17;
        const P: [f64; 5] = [
            -64.85021904942025,
            -122.88666844901361,
            -75.00855792314705,
            -16.157537187333652,
            -0.8750608600031904,
        ];
        const Q: [f64; 5] = [
            194.5506571482614,
            485.3903996359137,
            432.88106049129027,
            165.02700983169885,
            24.858464901423062,
        ];
        let (y, sp) = (self, Self::splat);
        let (ax, ay) = (x.abs().0, y.abs().0);
        let swap = [ay[0] > ax[0], ay[1] > ax[1], ay[2] > ax[2], ay[3] > ax[3]];
        let inf = f64::INFINITY;
        let both_inf = |i: usize| ax[i] == inf && ay[i] == inf;
        // t = min(|x|, |y|) / max(|x|, |y|); 1 when both are infinite
        let num = Self::by_lane(|i| {
            if both_inf(i) {
                1.0
            } else if swap[i] {
                ax[i]
            } else {
                ay[i]
            }
        });
        let den = Self::by_lane(|i| {
            if both_inf(i) {
                1.0
            } else if swap[i] {
                ay[i]
            } else {
                ax[i]
            }
        });
        let t = (num / den).0;
        // the range of t: small (< 0.66), medium (≤ 1 + √2) or big; NaN is small
        let small = |i: usize| !(t[i] >= 0.66);
        let big = |i: usize| !(t[i] <= SQRT_2 + 1.0);
        let pick = |i: usize, s: f64, m: f64, b: f64| {
            if small(i) {
                s
            } else if big(i) {
                b
            } else {
                m
            }
        };
        let offset = Self::by_lane(|i| pick(i, 0.0, FRAC_PI_4, FRAC_PI_2));
        let more = Self::by_lane(|i| pick(i, 0.0, MORE_BITS * 0.5, MORE_BITS));
        let a = Self::by_lane(|i| pick(i, t[i], t[i] - 1.0, -1.0));
        let b = Self::by_lane(|i| pick(i, 1.0, 1.0 + t[i], t[i]));
        let z = a / b;
        let zz = z * z;
        let z2 = zz * zz;
        let z4 = z2 * z2;
        let p = (sp(P[3]) * zz + sp(P[2])) * z2 + (sp(P[1]) * zz + sp(P[0])) + sp(P[4]) * z4;
        let q = z2 * (zz * sp(Q[3]) + sp(Q[2])) + (z4 * (sp(Q[4]) + zz) + (zz * sp(Q[1]) + sp(Q[0])));
        let re = (p / q * (z * zz) + z) + (offset + more);
        let (re, xs, ys) = (re.0, x.0, y.0);
        Self::by_lane(|i| {
            let r = if swap[i] { FRAC_PI_2 - re[i] } else { re[i] };
            let r = if xs[i] == 0.0 && ys[i] == 0.0 { 0.0 } else { r };
            let r = if xs[i].is_sign_negative() { PI - r } else { r };
            if ys[i].is_sign_negative() {
                -r
            } else {
                r
            }
        })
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
        assert_eq!(std::mem::align_of::<F64x4>(), 32);
    }

    /// `wide`'s `atan2` (its baseline build) of four lanes.
    fn wide_atan2(y: [f64; 4], x: [f64; 4]) -> [f64; 4] {
        wide::f64x4::new(y).atan2(wide::f64x4::new(x)).to_array()
    }

    #[test]
    fn atan2_is_wide_s_to_the_bit_and_within_2_ulp_of_libm() {
        // every quadrant, both orders of |y| and |x|, all three reduced ranges and their
        // borders (0.66, 1 + √2), ratios from 1e-300 to 1e300, and the special values
        let mut mags = vec![
            0.0,
            5e-324,
            1e-300,
            1e-20,
            0.4,
            0.66,
            1.0,
            1.5,
            2.414213562373095,
            3.0,
            1e20,
            1e300,
        ];
        let mut v = 1e-3f64;
        while v < 1e3 {
            mags.push(v);
            v *= 1.0 + 1.0 / 512.0;
        }
        let special = [f64::INFINITY, f64::NAN, f64::MAX, f64::MIN_POSITIVE];
        let (mut n, mut worst) = (0u64, 0u64);
        let mut check = |y: [f64; 4], x: [f64; 4]| {
            let got = F64x4::new(y).atan2(F64x4::new(x)).0;
            let want = wide_atan2(y, x);
            for i in 0..4 {
                let (g, w, l) = (got[i], want[i], y[i].atan2(x[i]));
                // the same bits, but for the sign of a zero result (wide's negation is 0 − r)
                let same = g.to_bits() == w.to_bits() || (g == 0.0 && w == 0.0) || (g.is_nan() && w.is_nan());
                assert!(same, "atan2({}, {}): {g} vs wide's {w}", y[i], x[i]);
                if l.is_nan() {
                    assert!(g.is_nan(), "atan2({}, {}) = {g}, not NaN", y[i], x[i]);
                } else if l == 0.0 || l.abs() == std::f64::consts::PI {
                    assert_eq!(g.to_bits(), l.to_bits(), "atan2({}, {})", y[i], x[i]);
                } else {
                    worst = worst.max(ulps(g, l));
                }
                n += 1;
            }
        };
        for &my in mags.iter().chain(&special) {
            // x sweeps against a fixed y, one lane per quadrant
            for &mx in [1.0, 0.7, 1e-8, 123.0].iter().chain(&special) {
                check([my, my, -my, -my], [mx, -mx, mx, -mx]);
                check([mx, -mx, mx, -mx], [my, my, -my, -my]);
            }
            check([my, -my, my, 0.0], [-0.0, 0.0, my, my]);
        }
        assert!(n > 100_000, "{n}");
        eprintln!("atan2: {n} lanes the same bits as wide's, at most {worst} ulp from libm's");
        assert!(worst <= 2, "worst {worst} ulp");
        // C's special cases
        let pi = std::f64::consts::PI;
        let y = [0.0, -0.0, 0.0, -0.0];
        let x = [0.0, 0.0, -0.0, -0.0];
        assert_eq!(
            F64x4::new(y).atan2(F64x4::new(x)).0.map(f64::to_bits),
            [0.0, -0.0, pi, -pi].map(f64::to_bits)
        );
        let inf = f64::INFINITY;
        let r = F64x4::new([inf, -inf, inf, 1.0])
            .atan2(F64x4::new([inf, inf, -inf, -inf]))
            .0;
        let want = [pi / 4.0, -pi / 4.0, 3.0 * pi / 4.0, pi];
        for i in 0..4 {
            assert!((r[i] - want[i]).abs() <= 4.0 * f64::EPSILON, "{r:?}");
        }
    }

    /// Units in the last place between two finite numbers of the same sign.
    fn ulps(a: f64, b: f64) -> u64 {
        assert_eq!(a.is_sign_negative(), b.is_sign_negative(), "{a} {b}");
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn tanh_is_within_3_ulp_of_libm_and_exact_where_it_must_be() {
        // a dense sweep of the range where tanh is neither ±1 nor x, and every binade below
        let (mut worst, mut n, mut same) = (0, 0u64, 0u64);
        let mut x = 1e-6f64;
        while x < 19.2 {
            for v in [x, -x] {
                let t = F64x4::splat(v).tanh().0;
                assert!(t.iter().all(|w| w.to_bits() == t[0].to_bits()));
                let u = ulps(t[0], v.tanh());
                worst = worst.max(u);
                same += u64::from(u == 0);
                n += 1;
            }
            x *= 1.0 + 1.0 / 4096.0;
        }
        let mut x = 1e-300f64;
        while x < 1e-6 {
            worst = worst.max(ulps(F64x4::splat(x).tanh().0[0], x.tanh()));
            x *= 1.37;
        }
        assert!(n > 50_000, "{n}");
        eprintln!("tanh against libm's: {same} of {n} the same bits, at most {worst} ulp apart");
        assert!(worst <= 3, "worst {worst} ulp");
        // exact: ±0, ±1 from 19.1 on (and at the infinities), NaN
        let t = F64x4::new([0.0, -0.0, 19.1, f64::NEG_INFINITY]).tanh().0;
        assert_eq!(t.map(f64::to_bits), [0.0f64, -0.0, 1.0, -1.0].map(f64::to_bits));
        let t = F64x4::new([f64::NAN, 1e300, -19.1, 19.0999]).tanh().0;
        assert!(t[0].is_nan());
        assert_eq!([t[1], t[2]], [1.0, -1.0]);
        assert!(t[3] <= 1.0);
        // each lane on its own
        let v = [0.3, -2.5, 1e-9, -11.0];
        let t = F64x4::new(v).tanh().0;
        for i in 0..4 {
            assert_eq!(t[i].to_bits(), F64x4::splat(v[i]).tanh().0[0].to_bits());
        }
    }
}
