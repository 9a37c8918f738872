//! Gain types shared by the laws: scalar-or-per-joint diagonal gains, per-parameter maps, and
//! the validation helpers that turn them into fixed-size vectors with typed errors.

use std::fmt;

use pkm_model::{Theta, Vector, PARAM_NAMES};
use serde::de::{self, Deserializer, SeqAccess, Unexpected, Visitor};
use serde::{Deserialize, Serialize};
use wide::{f64x4, CmpEq};

use crate::ConfigError;

/// A diagonal gain: one value for every joint, or one per joint.
///
/// In a scenario: `k1 = 1000.0` or `k1 = [1000.0, 900.0, 1000.0, 900.0]` (joints in order).
/// Anything else is an error that says what was found, e.g. "expected a number or a list of
/// numbers (one per joint), got a string \"big\"" (prefixed by the key, see [`keys`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Diag {
    /// The same value on every joint.
    Scalar(f64),
    /// One value per joint (length must equal the number of joints).
    PerJoint(Vec<f64>),
}

/// What a value was, in words, for the type errors of gains.
fn found(u: Unexpected<'_>) -> String {
    match u {
        Unexpected::Str(s) => format!("a string \"{s}\""),
        Unexpected::Bool(b) => format!("a boolean ({b})"),
        Unexpected::Map => "a table".into(),
        Unexpected::Seq => "a list".into(),
        Unexpected::Unit | Unexpected::Option => "nothing".into(),
        other => other.to_string(),
    }
}

impl<'de> Deserialize<'de> for Diag {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct DiagVisitor;
        const WANT: &str = "a number or a list of numbers (one per joint)";
        fn wrong<E: de::Error>(u: Unexpected<'_>) -> E {
            E::custom(format!("expected {WANT}, got {}", found(u)))
        }
        impl<'de> Visitor<'de> for DiagVisitor {
            type Value = Diag;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(WANT)
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Diag, E> {
                Ok(Diag::Scalar(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Diag, E> {
                Ok(Diag::Scalar(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Diag, E> {
                Ok(Diag::Scalar(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Diag, E> {
                Err(wrong(Unexpected::Str(v)))
            }
            fn visit_bool<E: de::Error>(self, v: bool) -> Result<Diag, E> {
                Err(wrong(Unexpected::Bool(v)))
            }
            fn visit_unit<E: de::Error>(self) -> Result<Diag, E> {
                Err(wrong(Unexpected::Unit))
            }
            fn visit_map<A: de::MapAccess<'de>>(self, _: A) -> Result<Diag, A::Error> {
                Err(wrong(Unexpected::Map))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Diag, A::Error> {
                let mut v = Vec::new();
                while let Some(Number(x)) = seq.next_element::<Number>().map_err(|e| {
                    de::Error::custom(format!("expected {WANT}; joint {} of the list: {e}", v.len() + 1))
                })? {
                    v.push(x);
                }
                Ok(Diag::PerJoint(v))
            }
        }
        d.deserialize_any(DiagVisitor)
    }
}

/// One number of a list (integers are taken as reals).
struct Number(f64);

impl<'de> Deserialize<'de> for Number {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct NumberVisitor;
        impl<'de> Visitor<'de> for NumberVisitor {
            type Value = Number;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Number, E> {
                Ok(Number(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Number, E> {
                Ok(Number(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Number, E> {
                Ok(Number(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Number, E> {
                Err(E::custom(format!(
                    "expected a number, got {}",
                    found(Unexpected::Str(v))
                )))
            }
            fn visit_bool<E: de::Error>(self, v: bool) -> Result<Number, E> {
                Err(E::custom(format!(
                    "expected a number, got {}",
                    found(Unexpected::Bool(v))
                )))
            }
            fn visit_map<A: de::MapAccess<'de>>(self, _: A) -> Result<Number, A::Error> {
                Err(de::Error::custom("expected a number, got a table"))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, _: A) -> Result<Number, A::Error> {
                Err(de::Error::custom("expected a number, got a list"))
            }
        }
        d.deserialize_any(NumberVisitor)
    }
}

/// Deserializers that put the key in front of a type error: serde's messages do not say which
/// field they are about, and a scenario's controller table is reported at its header line. Each
/// gain field of the laws uses the function named after its key
/// (`#[serde(deserialize_with = "keys::k1")]`), so `k1 = "big"` says
/// "`k1`: expected a number or a list of numbers (one per joint), got a string \"big\"".
pub mod keys {
    use serde::{Deserialize, Deserializer};

    /// `T` from `d`, its error prefixed with `` `key`: ``.
    pub fn named<'de, D: Deserializer<'de>, T: Deserialize<'de>>(d: D, key: &str) -> Result<T, D::Error> {
        T::deserialize(d).map_err(|e| serde::de::Error::custom(format!("`{key}`: {e}")))
    }

    macro_rules! named_keys {
        ($($k:ident),* $(,)?) => {
            $(
                #[doc = concat!("The gain `", stringify!($k), "`, named in its errors.")]
                pub fn $k<'de, D: Deserializer<'de>, T: Deserialize<'de>>(d: D) -> Result<T, D::Error> {
                    named(d, stringify!($k))
                }
            )*
        };
    }

    named_keys!(
        kp,
        ki,
        kd,
        gravity_compensation,
        integral_limit,
        torque_limit,
        theta,
        beta,
        r,
        rho_s,
        eta,
        e_floor,
        gamma,
        rho,
        k1,
        k2,
        k3,
        k4,
        xi,
        gamma_a,
        initial,
        bounds,
        lambda,
    );
}

impl From<f64> for Diag {
    fn from(v: f64) -> Self {
        Self::Scalar(v)
    }
}

/// What a gain may be.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bound {
    /// `> 0`.
    Positive,
    /// `≥ 0`.
    NonNegative,
    /// In the open interval `(lo, hi)`.
    Open(f64, f64),
}

impl Bound {
    fn ok(&self, v: f64) -> bool {
        v.is_finite()
            && match *self {
                Bound::Positive => v > 0.0,
                Bound::NonNegative => v >= 0.0,
                Bound::Open(lo, hi) => v > lo && v < hi,
            }
    }

    fn describe(&self) -> String {
        match *self {
            Bound::Positive => "a finite value > 0".into(),
            Bound::NonNegative => "a finite value ≥ 0".into(),
            Bound::Open(lo, hi) => format!("a value in the open interval ({lo}, {hi})"),
        }
    }
}

/// Checks a scalar gain.
pub fn check(field: &str, v: f64, bound: Bound) -> Result<f64, ConfigError> {
    if bound.ok(v) {
        Ok(v)
    } else {
        Err(ConfigError::Invalid {
            field: field.to_string(),
            value: format!("{v}"),
            allowed: bound.describe(),
        })
    }
}

impl Diag {
    /// The gain as an `N`-vector, every entry checked against `bound`. A bad entry of a list is
    /// named by its joint, counted from 1.
    pub fn to_vector<const N: usize>(&self, field: &str, bound: Bound) -> Result<Vector<N>, ConfigError> {
        let v = match self {
            Diag::Scalar(s) => Vector::<N>::repeat(*s),
            Diag::PerJoint(vals) => {
                if vals.len() != N {
                    return Err(ConfigError::Invalid {
                        field: field.to_string(),
                        value: format!("{vals:?} ({} values)", vals.len()),
                        allowed: format!("one value, or {N} values (one per joint)"),
                    });
                }
                Vector::<N>::from_column_slice(vals)
            }
        };
        for i in 0..N {
            if !bound.ok(v[i]) {
                return Err(ConfigError::Invalid {
                    field: field.to_string(),
                    value: match self {
                        Diag::Scalar(_) => format!("{}", v[i]),
                        Diag::PerJoint(_) => format!("{} at joint {}", v[i], i + 1),
                    },
                    allowed: bound.describe(),
                });
            }
        }
        Ok(v)
    }
}

/// Values per dynamic parameter, by name (`m_p`, `I_p`, `I_a`, `m_a_r_Ga`); absent = not set.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamMap<T> {
    /// Translating plate mass (kg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m_p: Option<T>,
    /// Tool-shaft inertia (kg·m²).
    #[serde(default, rename = "I_p", skip_serializing_if = "Option::is_none")]
    pub i_p: Option<T>,
    /// Arm inertia (kg·m²).
    #[serde(default, rename = "I_a", skip_serializing_if = "Option::is_none")]
    pub i_a: Option<T>,
    /// Arm first moment (kg·m).
    #[serde(default, rename = "m_a_r_Ga", skip_serializing_if = "Option::is_none")]
    pub ma_rga: Option<T>,
}

impl<T: Clone> ParamMap<T> {
    /// Entries in Θ order.
    pub fn as_array(&self) -> [Option<T>; 4] {
        [
            self.m_p.clone(),
            self.i_p.clone(),
            self.i_a.clone(),
            self.ma_rga.clone(),
        ]
    }
}

/// Adaptation set-up shared by the adaptive laws: which parameters adapt, how fast, from where,
/// and within which bounds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Adaptation {
    /// Adaptation gain per parameter (`Ξ` or `Γ_a` diagonal); 0 = not adapted.
    pub rate: Theta,
    /// Initial estimate.
    pub initial: Theta,
    /// Lower bound of the projection (−∞ = none).
    pub lower: Theta,
    /// Upper bound of the projection (+∞ = none).
    pub upper: Theta,
}

impl Adaptation {
    /// Builds and validates from the configuration maps (`rate_key` names the rates' table in
    /// errors: `xi` for adaptive TSM, `gamma_a` for Slotine-Li). Parameters without a rate keep
    /// their nominal value; adapted ones start at `initial` (default 0, as in the paper).
    pub fn from_maps(
        prefix: &str,
        rate_key: &str,
        rate: &ParamMap<f64>,
        initial: &ParamMap<f64>,
        bounds: &ParamMap<[f64; 2]>,
        nominal: &Theta,
    ) -> Result<Self, ConfigError> {
        let r = rate.as_array();
        let i0 = initial.as_array();
        let b = bounds.as_array();
        let mut out = Self {
            rate: Theta::zeros(),
            initial: *nominal,
            lower: Theta::repeat(f64::NEG_INFINITY),
            upper: Theta::repeat(f64::INFINITY),
        };
        let mut any = false;
        for j in 0..4 {
            if let Some(v) = r[j] {
                out.rate[j] = check(
                    &format!("{prefix}.{rate_key}.{}", PARAM_NAMES[j]),
                    v,
                    Bound::NonNegative,
                )?;
                if v > 0.0 {
                    any = true;
                    out.initial[j] = 0.0;
                }
            }
            if let Some(v) = i0[j] {
                if !v.is_finite() {
                    return Err(ConfigError::Invalid {
                        field: format!("{prefix}.initial.{}", PARAM_NAMES[j]),
                        value: format!("{v}"),
                        allowed: "a finite value".into(),
                    });
                }
                out.initial[j] = v;
            }
            if let Some([lo, hi]) = b[j] {
                if lo.is_nan() || hi.is_nan() || lo > hi {
                    return Err(ConfigError::Invalid {
                        field: format!("{prefix}.bounds.{}", PARAM_NAMES[j]),
                        value: format!("[{lo}, {hi}]"),
                        allowed: "[lower, upper] with lower ≤ upper".into(),
                    });
                }
                out.lower[j] = lo;
                out.upper[j] = hi;
                if out.initial[j] < lo || out.initial[j] > hi {
                    return Err(ConfigError::Invalid {
                        field: format!("{prefix}.initial.{}", PARAM_NAMES[j]),
                        value: format!("{}", out.initial[j]),
                        allowed: format!("within bounds [{lo}, {hi}]"),
                    });
                }
            }
        }
        if !any {
            return Err(ConfigError::Invalid {
                field: format!("{prefix}.{rate_key}"),
                value: "no parameter with a positive rate".into(),
                allowed: "at least one of m_p, I_p, I_a, m_a_r_Ga with a rate > 0".into(),
            });
        }
        Ok(out)
    }

    /// `Θ̂ + Δ` on the adapted entries, projected onto the bounds. An entry whose projected
    /// update is not finite (an overflow of `Δ` on absurd but finite inputs) keeps its value,
    /// so that the estimates can never become NaN or infinite.
    #[inline(always)]
    pub fn update(&self, theta: &mut Theta, delta: &Theta) {
        for j in 0..4 {
            if self.rate[j] != 0.0 {
                let next = (theta[j] + delta[j]).clamp(self.lower[j], self.upper[j]);
                if next.is_finite() {
                    theta[j] = next;
                }
            }
        }
    }
}

/// `sig(x)^a = |x|^a sign(x)`, element-wise (0 at 0, never NaN for finite x).
///
/// The exponent is classified once for the whole vector (see [`sig1`] for the fast paths), and
/// the square roots of up to four joints are taken together (`wide::f64x4`, lane by lane the
/// same correctly rounded operations as [`sig1`], so the same bits).
#[inline(always)]
pub fn sig<const N: usize>(x: &Vector<N>, a: f64) -> Vector<N> {
    if N > 4 {
        return x.map(|v| sig1(v, a));
    }
    let lanes = |p: fn(f64x4) -> f64x4| {
        let mut arr = [0.0; 4];
        arr[..N].copy_from_slice(x.as_slice());
        let v = f64x4::new(arr);
        let y = p(v.abs()).copysign(v);
        // sig(±0) = +0, as sig1
        let y = v.cmp_eq(f64x4::ZERO).blend(f64x4::ZERO, y).to_array();
        Vector::<N>::from_fn(|i, _| y[i])
    };
    match Power::of(a) {
        Power::ThreeQuarters => lanes(|m| {
            let r = m.sqrt();
            r * r.sqrt()
        }),
        Power::FiveQuarters => lanes(|m| m * m.sqrt().sqrt()),
        Power::Half => lanes(f64x4::sqrt),
        Power::Quarter => lanes(|m| m.sqrt().sqrt()),
        Power::ThreeHalves => lanes(|m| m * m.sqrt()),
        Power::SevenQuarters => lanes(|m| {
            let r = m.sqrt();
            m * r * r.sqrt()
        }),
        Power::Other => x.map(|v| signed(v, |m| m.powf(a))),
    }
}

/// Scalar `sig(x)^a`.
///
/// Exponents that are multiples of 1/4 up to 2 (Table II's γ = 1.25, 2 − γ = 0.75, ρ = 0.75
/// among them) are computed with square roots instead of `powf`, several times faster and
/// within 2 ulp of `powf`.
#[inline(always)]
pub fn sig1(x: f64, a: f64) -> f64 {
    match Power::of(a) {
        Power::ThreeQuarters => signed(x, three_quarters),
        Power::FiveQuarters => signed(x, five_quarters),
        Power::Half => signed(x, f64::sqrt),
        Power::Quarter => signed(x, quarter),
        Power::ThreeHalves => signed(x, three_halves),
        Power::SevenQuarters => signed(x, seven_quarters),
        Power::Other => signed(x, |m| m.powf(a)),
    }
}

/// The exponents with a square-root form.
#[derive(Clone, Copy)]
enum Power {
    ThreeQuarters,
    FiveQuarters,
    Half,
    Quarter,
    ThreeHalves,
    SevenQuarters,
    Other,
}

impl Power {
    #[inline(always)]
    fn of(a: f64) -> Self {
        if a == 0.75 {
            Self::ThreeQuarters
        } else if a == 1.25 {
            Self::FiveQuarters
        } else if a == 0.5 {
            Self::Half
        } else if a == 0.25 {
            Self::Quarter
        } else if a == 1.5 {
            Self::ThreeHalves
        } else if a == 1.75 {
            Self::SevenQuarters
        } else {
            Self::Other
        }
    }
}

/// `p(|x|)` with the sign of `x`, and 0 at 0.
#[inline(always)]
fn signed(x: f64, p: impl Fn(f64) -> f64) -> f64 {
    if x == 0.0 {
        return 0.0;
    }
    p(x.abs()).copysign(x)
}

#[inline(always)]
fn three_quarters(m: f64) -> f64 {
    let r = m.sqrt();
    r * r.sqrt()
}

#[inline(always)]
fn five_quarters(m: f64) -> f64 {
    m * m.sqrt().sqrt()
}

#[inline(always)]
fn quarter(m: f64) -> f64 {
    m.sqrt().sqrt()
}

#[inline(always)]
fn three_halves(m: f64) -> f64 {
    m * m.sqrt()
}

#[inline(always)]
fn seven_quarters(m: f64) -> f64 {
    let r = m.sqrt();
    m * r * r.sqrt()
}

/// Element-wise sign with `sign(0) = 0`.
#[inline(always)]
pub fn sign<const N: usize>(x: &Vector<N>) -> Vector<N> {
    x.map(|v| {
        if v > 0.0 {
            1.0
        } else if v < 0.0 {
            -1.0
        } else {
            0.0
        }
    })
}

/// The meaning, unit and typical range (Veloce) of a gain of any law, by its configuration key,
/// as docs/controllers.md gives them (a test checks that every law's keys have one and appear
/// there); `None` for a key no law has.
pub fn meaning(name: &str) -> Option<&'static str> {
    match name {
        "kp" => {
            Some("stiffness (N·m/rad; PD/PID/augmented PD: 500-5000) or ω² of the outer loop (computed torque, 1/s²)")
        }
        "kd" => Some("damping (N·m·s/rad, 5-50) or 2ζω of the outer loop (computed torque, 1/s)"),
        "ki" => Some("integral gain (N·m/(rad·s))"),
        "integral_limit" => Some("clamp of |K_i z| (N·m)"),
        "torque_limit" => Some("level beyond which integration stops (N·m)"),
        "lambda" => Some("Λ, bandwidth of s = ė + Λe (1/s, 20-100)"),
        "beta" => Some("weight of the velocity term of s (TSM: rad^(1−γ)·s^γ, 1e-3-1e-2; standard TSM: surface slope)"),
        "gamma" => Some("velocity exponent, in (1, 2) (–, 1.1-1.9)"),
        "rho" => Some("exponent of the reaching term, in (0, 1) (–, 0.5-0.9)"),
        "k1" => Some("linear feedback on s (N·m/rad, 100-5000)"),
        "k2" => Some("finite-time reaching gain (N·m/rad^ρ, 1-100)"),
        "k3" => Some("weight of s in the adaptation (N·m/rad, 1-100)"),
        "k4" => Some("weight of sig(s)^ρ in the adaptation (N·m/rad^ρ, 0.1-10)"),
        "xi" => Some("adaptation rate Ξ of this parameter"),
        "gamma_a" => Some("adaptation rate Γ_a of this parameter"),
        "initial" => Some("initial estimate Θ̂(0) of this parameter (SI)"),
        "theta" => Some("model parameter Θ (m_p kg, I_p kg·m², I_a kg·m², m_a r_Ga kg·m)"),
        "r" => Some("exponent q/p of the standard TSM surface (–)"),
        "rho_s" => Some("bound on the model error (rad/s²)"),
        "eta" => Some("reaching margin (rad/s²)"),
        "e_floor" => Some("floor on |e| in the singular term (rad)"),
        "bounds" => Some("projection bound of this parameter (SI)"),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn quarter_powers_agree_with_powf() {
        for a in [0.25, 0.5, 0.75, 1.25, 1.5, 1.75, 0.6, 1.1] {
            let mut x = 1e-12f64;
            while x < 1e6 {
                for v in [x, -x] {
                    let got = super::sig1(v, a);
                    let want = v.abs().powf(a).copysign(v);
                    assert!(
                        (got - want).abs() <= 4.0 * f64::EPSILON * want.abs(),
                        "a={a} x={v}: {got} vs {want}"
                    );
                }
                x *= 1.37;
            }
        }
        assert_eq!(super::sig1(0.0, 0.75), 0.0);
        // the vector form runs the same operations: the same bits, zeros included
        for a in [0.25, 0.5, 0.75, 1.25, 1.5, 1.75, 0.6] {
            let mut x = 1e-9f64;
            while x < 1e3 {
                let v = pkm_model::Vector::<4>::new(x, -x * 0.7, 0.0, -0.0);
                let s = super::sig(&v, a);
                for i in 0..4 {
                    assert_eq!(s[i].to_bits(), super::sig1(v[i], a).to_bits(), "a={a} x={}", v[i]);
                }
                let v3 = pkm_model::Vector::<3>::new(x, -x, x * 3.0);
                let s3 = super::sig(&v3, a);
                for i in 0..3 {
                    assert_eq!(s3[i].to_bits(), super::sig1(v3[i], a).to_bits());
                }
                x *= 1.9;
            }
        }
        assert!(super::sig1(f64::INFINITY, 0.75).is_infinite());
    }
}
