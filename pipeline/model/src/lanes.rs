//! Four `f64` lanes as one value, and an `exp`/`expm1` of fixed algorithm over them: the number
//! types of [`crate::batch`], which evaluates the calibration's model gradient for four samples
//! per instruction.
//!
//! [`Lanes`] is what the kernels are written against. It has two implementations that perform
//! the same IEEE operations lane by lane, so they compute the same bits:
//! - [`F64x4`], a plain `[f64; 4]` with element-wise operators: the portable path (aarch64,
//!   x86-64 without AVX2);
//! - `Avx4`, one 256-bit AVX register per value, private to this crate and only created inside
//!   functions compiled for AVX2 on a CPU that has it. The compiler's own vectorization of the
//!   portable type was measured first: it split the kernel into 128-bit and scalar pieces and
//!   gained 1.3–1.45× where these registers gain 2× (see `docs/benchmarks.md`).
//!
//! Neither uses fused multiply-adds (Rust never contracts `a·b + c`), so the AVX2 and portable
//! builds agree bit for bit; the tests compare them on every CPU that has AVX2.
//!
//! # Why an exponential of our own
//! libm's `exp` and `expm1` are scalar calls (a quarter of the calibration's time when they were
//! called per sample), and glibc picks a different implementation per CPU (`__expm1_fma` on a
//! CPU with FMA), so their last bits may depend on the machine. [`exp`] and [`expm1`] here are
//! one fixed sequence of IEEE operations, the same on every machine:
//!
//! 1. range reduction `x = k·ln 2 + r`, `k = round(x / ln 2)` (by the 1.5·2⁵² shift, which
//!    rounds to nearest even), `r = (x − k·ln2_hi) − k·ln2_lo` with ln 2 split so that `k·ln2_hi`
//!    is exact for |k| < 2²⁰ (Cody & Waite 1980);
//! 2. `e^r − 1` for |r| ≤ ln 2 / 2 by its Taylor series to degree 13, evaluated as
//!    `r + r²·Q(r)` with Q by Estrin's scheme (a tree, for latency; the first omitted term,
//!    r¹⁴/14!, is below 5·10⁻¹⁸ relative: under a quarter of an ulp);
//! 3. `e^x = 2^k·(1 + p)` and `e^x − 1 = 2^k·p + (2^k − 1)` (the second exact for the k that
//!    matter), with 2^k applied as two powers of two so that results down to the subnormal
//!    range and up to overflow come out right.
//!
//! Accuracy, held by the tests against libm over the model's ranges and beyond: within 2 ulp of
//! libm for `exp` on [−745, 709.7] and `expm1` on [−40, 700] (measured: 1 and 2 ulp), including
//! tiny arguments (where `expm1(x) ≈ x` keeps full relative precision). NaN propagates;
//! `exp(x)` is 0 below about −745 and +∞ above about 709.78, as libm's.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The most lanes any [`Lanes`] type has: the size of a stack buffer for one value.
pub const MAX_LANES: usize = 8;

/// Four `f64` lanes with the operations the model kernels need, each acting on every lane on
/// its own with IEEE semantics (comparisons are false for NaN, as Rust's).
pub trait Lanes:
    Copy
    + Add<Output = Self>
    + Add<f64, Output = Self>
    + Sub<Output = Self>
    + Sub<f64, Output = Self>
    + Mul<Output = Self>
    + Mul<f64, Output = Self>
    + Div<Output = Self>
    + Div<f64, Output = Self>
    + Neg<Output = Self>
{
    /// A per-lane truth value, the result of a comparison.
    type Mask: Copy;
    /// Lanes per value (at most [`MAX_LANES`]).
    const LANES: usize;
    /// Every lane `v`.
    fn splat(v: f64) -> Self;
    /// The value whose lane `l` is `f(l)`.
    fn gather(f: impl FnMut(usize) -> f64) -> Self;
    /// The lanes from `values[..LANES]`.
    fn load(values: &[f64]) -> Self;
    /// Writes the lanes to `out[..LANES]`.
    fn store(self, out: &mut [f64]);
    /// √x per lane (IEEE-754 correctly rounded).
    fn sqrt(self) -> Self;
    /// ⌊x⌋ per lane.
    fn floor(self) -> Self;
    /// |x|: the sign bit cleared.
    fn abs(self) -> Self;
    /// x > y per lane.
    fn gt(self, other: Self) -> Self::Mask;
    /// x ≥ y per lane.
    fn ge(self, other: Self) -> Self::Mask;
    /// x < y per lane.
    fn lt(self, other: Self) -> Self::Mask;
    /// x ≤ y per lane.
    fn le(self, other: Self) -> Self::Mask;
    /// Both masks set, per lane.
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// `if_true` where the mask is set, `if_false` elsewhere, lane by lane.
    fn select(mask: Self::Mask, if_true: Self, if_false: Self) -> Self;
    /// 2^(e − 1023) for lanes holding an integer e in 1..=2046: the value whose exponent
    /// field is e (built from the bits of e + 2⁵², whose low bits hold e).
    fn biased_exponent_power(self) -> Self;
}

/// Four `f64` lanes as a plain array: the portable [`Lanes`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(32))]
pub struct F64x4(pub [f64; 4]);

/// A lane mask of [`F64x4`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Mask4(pub [bool; 4]);

impl F64x4 {
    /// The value whose lane `l` is `f(l)`.
    #[inline(always)]
    pub fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        Self(std::array::from_fn(f))
    }

    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Self([f(self.0[0]), f(self.0[1]), f(self.0[2]), f(self.0[3])])
    }

    #[inline(always)]
    fn zip(self, other: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let (a, b) = (self.0, other.0);
        Self([f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])])
    }

    #[inline(always)]
    fn compare(self, other: Self, f: impl Fn(f64, f64) -> bool) -> Mask4 {
        let (a, b) = (self.0, other.0);
        Mask4([f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])])
    }
}

/// The four comparisons of [`Lanes`], lane by lane with Rust's operators.
macro_rules! portable_comparisons {
    ($($method:ident $operator:tt),+) => {
        $(
            #[inline(always)]
            fn $method(self, other: Self) -> Mask4 {
                self.compare(other, |a, b| a $operator b)
            }
        )+
    };
}

impl Lanes for F64x4 {
    type Mask = Mask4;
    const LANES: usize = 4;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        Self([v; 4])
    }

    #[inline(always)]
    fn gather(f: impl FnMut(usize) -> f64) -> Self {
        Self(std::array::from_fn(f))
    }

    #[inline(always)]
    fn load(values: &[f64]) -> Self {
        Self([values[0], values[1], values[2], values[3]])
    }

    #[inline(always)]
    fn store(self, out: &mut [f64]) {
        out[..4].copy_from_slice(&self.0);
    }

    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }

    #[inline(always)]
    fn floor(self) -> Self {
        self.map(f64::floor)
    }

    #[inline(always)]
    fn abs(self) -> Self {
        self.map(f64::abs)
    }

    portable_comparisons!(gt >, ge >=, lt <, le <=);

    #[inline(always)]
    fn and(a: Mask4, b: Mask4) -> Mask4 {
        let (a, b) = (a.0, b.0);
        Mask4([a[0] & b[0], a[1] & b[1], a[2] & b[2], a[3] & b[3]])
    }

    #[inline(always)]
    fn select(mask: Mask4, if_true: Self, if_false: Self) -> Self {
        let (m, a, b) = (mask.0, if_true.0, if_false.0);
        Self([
            if m[0] { a[0] } else { b[0] },
            if m[1] { a[1] } else { b[1] },
            if m[2] { a[2] } else { b[2] },
            if m[3] { a[3] } else { b[3] },
        ])
    }

    #[inline(always)]
    fn biased_exponent_power(self) -> Self {
        self.map(|e| f64::from_bits((e + TWO_TO_52).to_bits() << 52))
    }
}

/// The four arithmetic operators of a [`Lanes`] type (`impl[generics] Type`): `Type op Type`
/// is the listed body over the two operands, `Type op f64` the same operation with the scalar
/// in every lane. One IEEE operation per lane either way, as the trait requires.
macro_rules! lanes_operators {
    (
        impl $generics:tt $type:ty,
        |$a:ident, $b:ident| { $($trait:ident::$method:ident => $body:expr),+ $(,)? }
    ) => {
        $(lanes_operators!(@one $generics $type, |$a, $b| $trait::$method => $body);)+
    };
    (@one [$($g:tt)*] $type:ty, |$a:ident, $b:ident| $trait:ident::$method:ident => $body:expr) => {
        impl<$($g)*> $trait for $type {
            type Output = $type;
            #[inline(always)]
            fn $method(self, rhs: $type) -> $type {
                let ($a, $b) = (self, rhs);
                $body
            }
        }
        impl<$($g)*> $trait<f64> for $type {
            type Output = $type;
            #[inline(always)]
            fn $method(self, rhs: f64) -> $type {
                self.$method(<$type as Lanes>::splat(rhs))
            }
        }
    };
}
lanes_operators!(impl[] F64x4, |a, b| {
    Add::add => a.zip(b, |x, y| x + y),
    Sub::sub => a.zip(b, |x, y| x - y),
    Mul::mul => a.zip(b, |x, y| x * y),
    Div::div => a.zip(b, |x, y| x / y),
});

impl Neg for F64x4 {
    type Output = F64x4;
    #[inline(always)]
    fn neg(self) -> F64x4 {
        self.map(|a| -a)
    }
}

/// Two values of a [`Lanes`] type as one of twice the width: every operation is issued on both
/// halves, which are independent, so a kernel whose operations form long dependency chains
/// (the model's: divisions, square roots and exponentials in series) keeps twice as many
/// chains in flight. The same operations lane by lane as `T`, so the same bits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Twice<T>(pub T, pub T);

/// The four comparisons of [`Lanes`] on both halves.
macro_rules! twice_comparisons {
    ($($method:ident),+) => {
        $(
            #[inline(always)]
            fn $method(self, other: Self) -> Self::Mask {
                (self.0.$method(other.0), self.1.$method(other.1))
            }
        )+
    };
}

impl<T: Lanes> Lanes for Twice<T> {
    type Mask = (T::Mask, T::Mask);
    const LANES: usize = 2 * T::LANES;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        Twice(T::splat(v), T::splat(v))
    }

    #[inline(always)]
    fn gather(mut f: impl FnMut(usize) -> f64) -> Self {
        let low = T::gather(&mut f);
        Twice(low, T::gather(|l| f(l + T::LANES)))
    }

    #[inline(always)]
    fn load(values: &[f64]) -> Self {
        Twice(T::load(values), T::load(&values[T::LANES..]))
    }

    #[inline(always)]
    fn store(self, out: &mut [f64]) {
        self.0.store(&mut out[..T::LANES]);
        self.1.store(&mut out[T::LANES..]);
    }

    #[inline(always)]
    fn sqrt(self) -> Self {
        Twice(self.0.sqrt(), self.1.sqrt())
    }

    #[inline(always)]
    fn floor(self) -> Self {
        Twice(self.0.floor(), self.1.floor())
    }

    #[inline(always)]
    fn abs(self) -> Self {
        Twice(self.0.abs(), self.1.abs())
    }

    twice_comparisons!(gt, ge, lt, le);

    #[inline(always)]
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        (T::and(a.0, b.0), T::and(a.1, b.1))
    }

    #[inline(always)]
    fn select(mask: Self::Mask, if_true: Self, if_false: Self) -> Self {
        Twice(
            T::select(mask.0, if_true.0, if_false.0),
            T::select(mask.1, if_true.1, if_false.1),
        )
    }

    #[inline(always)]
    fn biased_exponent_power(self) -> Self {
        Twice(
            self.0.biased_exponent_power(),
            self.1.biased_exponent_power(),
        )
    }
}

lanes_operators!(impl[T: Lanes] Twice<T>, |a, b| {
    Add::add => Twice(a.0 + b.0, a.1 + b.1),
    Sub::sub => Twice(a.0 - b.0, a.1 - b.1),
    Mul::mul => Twice(a.0 * b.0, a.1 * b.1),
    Div::div => Twice(a.0 / b.0, a.1 / b.1),
});

impl<T: Lanes> Neg for Twice<T> {
    type Output = Twice<T>;
    #[inline(always)]
    fn neg(self) -> Twice<T> {
        Twice(-self.0, -self.1)
    }
}

/// One 256-bit AVX register as four lanes.
///
/// # Safety
/// A value of this type exists only where the CPU has AVX2: it is created only inside
/// functions marked `#[target_feature(enable = "avx2")]`, which are called only after
/// `is_x86_feature_detected!("avx2")`. The operations are `#[inline(always)]` wrappers of AVX
/// intrinsics, so inside such a function each compiles to one instruction.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(crate) struct Avx4(std::arch::x86_64::__m256d);

#[cfg(target_arch = "x86_64")]
mod avx {
    use super::{Avx4, Lanes, TWO_TO_52};
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    lanes_operators!(impl[] Avx4, |a, b| {
        // SAFETY: an Avx4 exists only on a CPU with AVX2 (see the type).
        Add::add => Avx4(unsafe { _mm256_add_pd(a.0, b.0) }),
        // SAFETY: an Avx4 exists only on a CPU with AVX2 (see the type).
        Sub::sub => Avx4(unsafe { _mm256_sub_pd(a.0, b.0) }),
        // SAFETY: an Avx4 exists only on a CPU with AVX2 (see the type).
        Mul::mul => Avx4(unsafe { _mm256_mul_pd(a.0, b.0) }),
        // SAFETY: an Avx4 exists only on a CPU with AVX2 (see the type).
        Div::div => Avx4(unsafe { _mm256_div_pd(a.0, b.0) }),
    });

    impl Neg for Avx4 {
        type Output = Avx4;
        #[inline(always)]
        fn neg(self) -> Avx4 {
            // Flips the sign bit only, as Rust's `-x` does (NaN and ±0 included).
            // SAFETY: an Avx4 exists only on a CPU with AVX2.
            Avx4(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
        }
    }

    impl Avx4 {
        /// All ones in the lanes where predicate `P` of `_mm256_cmp_pd` holds, zeros elsewhere.
        #[inline(always)]
        fn compare<const P: i32>(self, other: Self) -> Self {
            // SAFETY: AVX2 (see the type).
            Avx4(unsafe { _mm256_cmp_pd::<P>(self.0, other.0) })
        }
    }

    /// The four comparisons of [`Lanes`], each one `_mm256_cmp_pd` with its predicate.
    macro_rules! avx_comparisons {
        ($($method:ident $predicate:ident),+) => {
            $(
                #[inline(always)]
                fn $method(self, other: Self) -> Self {
                    self.compare::<$predicate>(other)
                }
            )+
        };
    }

    /// The comparisons are the ordered, quiet predicates: false when either lane is NaN, as
    /// Rust's `<`, `<=`, `>`, `>=` are.
    impl Lanes for Avx4 {
        type Mask = Avx4;
        const LANES: usize = 4;

        #[inline(always)]
        fn splat(v: f64) -> Self {
            // SAFETY: called only where the CPU has AVX2 (see the type).
            Avx4(unsafe { _mm256_set1_pd(v) })
        }

        #[inline(always)]
        fn gather(mut f: impl FnMut(usize) -> f64) -> Self {
            // SAFETY: AVX2 (see the type). `set_pd` takes the lanes highest first.
            Avx4(unsafe { _mm256_set_pd(f(3), f(2), f(1), f(0)) })
        }

        #[inline(always)]
        fn load(values: &[f64]) -> Self {
            let values = &values[..4];
            // SAFETY: AVX2 (see the type); `values` holds exactly the four values read.
            Avx4(unsafe { _mm256_loadu_pd(values.as_ptr()) })
        }

        #[inline(always)]
        fn store(self, out: &mut [f64]) {
            let out = &mut out[..4];
            // SAFETY: AVX2 (see the type); `out` has room for exactly the four values.
            unsafe { _mm256_storeu_pd(out.as_mut_ptr(), self.0) };
        }

        #[inline(always)]
        fn sqrt(self) -> Self {
            // SAFETY: AVX2 (see the type). Correctly rounded, as f64::sqrt.
            Avx4(unsafe { _mm256_sqrt_pd(self.0) })
        }

        #[inline(always)]
        fn floor(self) -> Self {
            // SAFETY: AVX2 (see the type). Exact, as f64::floor.
            Avx4(unsafe { _mm256_floor_pd(self.0) })
        }

        #[inline(always)]
        fn abs(self) -> Self {
            // SAFETY: AVX2 (see the type). Clears the sign bit, as f64::abs.
            Avx4(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) })
        }

        avx_comparisons!(gt _CMP_GT_OQ, ge _CMP_GE_OQ, lt _CMP_LT_OQ, le _CMP_LE_OQ);

        #[inline(always)]
        fn and(a: Self, b: Self) -> Self {
            // SAFETY: AVX2 (see the type).
            Avx4(unsafe { _mm256_and_pd(a.0, b.0) })
        }

        #[inline(always)]
        fn select(mask: Self, if_true: Self, if_false: Self) -> Self {
            // SAFETY: AVX2 (see the type). blendv takes each lane's sign bit, all ones or all
            // zeros in a comparison's result.
            Avx4(unsafe { _mm256_blendv_pd(if_false.0, if_true.0, mask.0) })
        }

        #[inline(always)]
        fn biased_exponent_power(self) -> Self {
            // SAFETY: AVX2 (see the type): the 64-bit shift is an AVX2 instruction.
            Avx4(unsafe {
                let bits = _mm256_castpd_si256(_mm256_add_pd(self.0, _mm256_set1_pd(TWO_TO_52)));
                _mm256_castsi256_pd(_mm256_slli_epi64::<52>(bits))
            })
        }
    }
}

/// 2⁵²: a value in [0, 2⁵²) added to it has its integer part in the low mantissa bits.
const TWO_TO_52: f64 = 4_503_599_627_370_496.0;
/// ln 2 in two parts: the high part has 32 significant bits, so k·LN2_HI is exact for the k of
/// any finite argument; LN2_HI + LN2_LO is ln 2 to about 2⁻⁸⁵.
const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000); // 0.693147180369123816490
const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76); // 1.90821492927058770002e-10
const LOG2_E: f64 = std::f64::consts::LOG2_E;
/// 1.5·2⁵²: adding it rounds a value of magnitude < 2⁵¹ to the nearest integer (ties to even).
const ROUNDING_SHIFT: f64 = 6_755_399_441_055_744.0;
/// Beyond these the result is 0 (or −1) and +∞ whatever x is; clamping keeps k in range.
const LOWEST: f64 = -746.0;
const HIGHEST: f64 = 710.0;

/// Reciprocal factorials 1/n! for n = 2..=13, the Taylor coefficients of e^r − 1 after r.
const INVERSE_FACTORIALS: [f64; 12] = {
    let mut c = [0.0; 12];
    let mut factorial = 1.0;
    let mut n = 2;
    while n <= 13 {
        factorial *= n as f64;
        c[n - 2] = 1.0 / factorial;
        n += 1;
    }
    c
};

/// `x` reduced: (k as a float, 2^k as two factors, p = e^r − 1).
#[inline(always)]
fn reduce<V: Lanes>(x: V) -> (V, [V; 2], V) {
    // Clamp with comparisons (not f64::max/min, which would turn NaN into the bound).
    let x = V::select(x.lt(V::splat(LOWEST)), V::splat(LOWEST), x);
    let x = V::select(x.gt(V::splat(HIGHEST)), V::splat(HIGHEST), x);
    let k = (x * LOG2_E + ROUNDING_SHIFT) - ROUNDING_SHIFT;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // e^r − 1 = r + r²·Q(r), Q(r) = 1/2! + r/3! + … + r¹¹/13!, by Estrin's scheme (pairs,
    // then pairs of pairs with r², r⁴, r⁸): the same terms as Horner's rule but in a tree of
    // depth 5 instead of a chain of 12 multiply-adds, which set the kernels' latency.
    let c = INVERSE_FACTORIALS;
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let pair = |i: usize| r * c[2 * i + 1] + c[2 * i];
    let (a0, a1, a2, a3, a4, a5) = (pair(0), pair(1), pair(2), pair(3), pair(4), pair(5));
    let b0 = a1 * r2 + a0;
    let b1 = a3 * r2 + a2;
    let b2 = a5 * r2 + a4;
    let q = (b1 * r4 + b0) + b2 * r8;
    let p = r2 * q + r;
    // 2^k = 2^h · 2^(k−h), h = ⌊k/2⌋: each factor is a normal power of two for every k the
    // clamp allows (−1077 ≤ k ≤ 1025); a value multiplied by the first and then the second is
    // rounded once, at the second, so results near overflow stay finite and those in the
    // subnormal range are rounded correctly.
    let h = (k * 0.5).floor();
    let s1 = (h + 1023.0).biased_exponent_power();
    let s2 = ((k - h) + 1023.0).biased_exponent_power();
    (k, [s1, s2], p)
}

/// e^x, lane by lane (see the module's notes for the algorithm and its accuracy).
#[inline(always)]
pub fn exp<V: Lanes>(x: V) -> V {
    let (_, [s1, s2], p) = reduce(x);
    ((p + 1.0) * s1) * s2
}

/// e^x − 1, lane by lane, accurate for tiny x too (see the module's notes).
#[inline(always)]
pub fn expm1<V: Lanes>(x: V) -> V {
    let (k, [s1, s2], p) = reduce(x);
    // 2^k·p + (2^k − 1): for k = 0 this is p itself; 2^k − 1 is exact for −53 ≤ k ≤ 53, and
    // below that one term dominates so completely that its rounding is the result's. Above
    // k = 60 the −1 is far below half an ulp of e^x, so e^x − 1 is computed as e^x is (2^k
    // alone would overflow before the result does).
    let scale = s1 * s2;
    let moderate = p * scale + (scale - 1.0);
    let large = (((p + 1.0) * s1) * s2) - 1.0;
    V::select(k.gt(V::splat(60.0)), large, moderate)
}

/// Runs `f` with the widest [`Lanes`] this CPU has: `Avx4` where AVX2 is detected, [`F64x4`]
/// elsewhere or when `portable` is set (for the tests that compare the two). `f` is generic
/// over the lane type and is compiled, always inlined, inside a function with AVX2 enabled.
#[inline(always)]
pub fn with_widest_lanes<R>(portable: bool, f: impl LaneTask<Output = R>) -> R {
    #[cfg(target_arch = "x86_64")]
    if !portable && std::arch::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        fn run<T: LaneTask>(task: T) -> T::Output {
            task.run::<Twice<Avx4>>()
        }
        // SAFETY: the CPU has AVX2 (detected just above): the Avx4 values `run` creates are
        // valid there.
        return unsafe { run(f) };
    }
    let _ = portable;
    f.run::<Twice<F64x4>>()
}

/// Work written once for any [`Lanes`] type (a closure cannot be generic, so a task is a type).
/// Implementations mark `run` `#[inline(always)]`: only then is it compiled inside
/// [`with_widest_lanes`]'s AVX2 function, where the `Avx4` operations become instructions.
pub trait LaneTask {
    /// What the task returns.
    type Output;
    /// The work, on lanes of type `V`.
    fn run<V: Lanes>(self) -> Self::Output;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place between two finite doubles of the same sign (or
    /// zero): the count of representable values between them.
    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        let key = |v: f64| {
            let bits = v.to_bits() as i64;
            if bits < 0 {
                i64::MIN - bits
            } else {
                bits
            }
        };
        key(a).abs_diff(key(b))
    }

    /// Deterministic spread of arguments over [lo, hi]: an equidistant grid plus a
    /// pseudo-random set (a 64-bit LCG, so the test needs no crate).
    fn arguments(lo: f64, hi: f64, count: usize) -> Vec<f64> {
        let mut state = 0x9E37_79B9_7F4A_7C15_u64;
        let mut out: Vec<f64> = (0..=count)
            .map(|i| lo + (hi - lo) * i as f64 / count as f64)
            .collect();
        for _ in 0..count {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            out.push(lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64));
        }
        out
    }

    /// `exp` or `expm1` of every argument, through the widest lanes or the portable ones.
    struct Evaluate<'a> {
        xs: &'a [f64],
        minus_one: bool,
    }

    impl LaneTask for Evaluate<'_> {
        type Output = Vec<f64>;
        fn run<V: Lanes>(self) -> Vec<f64> {
            let mut out = Vec::with_capacity(self.xs.len());
            let mut lanes = [0.0; MAX_LANES];
            for chunk in self.xs.chunks(V::LANES) {
                let x = V::gather(|l| chunk[l.min(chunk.len() - 1)]);
                let y = if self.minus_one { expm1(x) } else { exp(x) };
                y.store(&mut lanes);
                out.extend_from_slice(&lanes[..chunk.len()]);
            }
            out
        }
    }

    /// The worst distance from libm, checking on the way that the AVX2 lanes (where the CPU
    /// has them) give the portable lanes' bits.
    fn worst(minus_one: bool, xs: &[f64]) -> (u64, f64) {
        let widest = with_widest_lanes(false, Evaluate { xs, minus_one });
        let portable = with_widest_lanes(true, Evaluate { xs, minus_one });
        let reference = if minus_one { f64::exp_m1 } else { f64::exp };
        let mut worst = (0, 0.0);
        for ((&x, &a), &b) in xs.iter().zip(&widest).zip(&portable) {
            assert_eq!(
                a.to_bits(),
                b.to_bits(),
                "widest vs portable lanes at x = {x:e}"
            );
            let d = ulps(b, reference(x));
            if d > worst.0 {
                worst = (d, x);
            }
        }
        worst
    }

    /// glibc's exp and expm1 are within 1 ulp of the true value, so at most 2 ulp from them
    /// bounds ours at 3. Measured over these sets: exp 1 ulp; expm1 2 ulp, just above
    /// ln 2 / 2 (k = 1, where 2p + 1 adds two roundings), 1 ulp elsewhere.
    const BOUND_ULP: u64 = 2;

    #[test]
    fn exp_is_within_two_ulp_of_libm() {
        for (lo, hi) in [(-700.0, 700.0), (-20.0, 20.0), (-1.0, 1.0), (-1e-3, 1e-3)] {
            let (d, x) = worst(false, &arguments(lo, hi, 200_000));
            assert!(d <= BOUND_ULP, "exp on [{lo}, {hi}]: {d} ulp at x = {x:e}");
        }
    }

    #[test]
    fn expm1_is_within_two_ulp_of_libm_including_tiny_arguments() {
        let ranges = [
            (-40.0, 700.0),
            (-5.0, 5.0),
            (-0.36, 0.36),
            (-1e-6, 1e-6),
            (-1e-12, 1e-12),
        ];
        for (lo, hi) in ranges {
            let (d, x) = worst(true, &arguments(lo, hi, 200_000));
            assert!(
                d <= BOUND_ULP,
                "expm1 on [{lo}, {hi}]: {d} ulp at x = {x:e}"
            );
        }
    }

    #[test]
    fn limits_and_nan() {
        let xs = [f64::NAN, -800.0, 800.0, 0.0];
        let e = F64x4(
            with_widest_lanes(
                false,
                Evaluate {
                    xs: &xs,
                    minus_one: false,
                },
            )
            .try_into()
            .unwrap(),
        );
        let m = F64x4(
            with_widest_lanes(
                false,
                Evaluate {
                    xs: &xs,
                    minus_one: true,
                },
            )
            .try_into()
            .unwrap(),
        );
        assert!(e.0[0].is_nan() && m.0[0].is_nan());
        assert_eq!(e.0[1], 0.0);
        assert_eq!(m.0[1], -1.0);
        assert_eq!(e.0[2], f64::INFINITY);
        assert_eq!(m.0[2], f64::INFINITY);
        assert_eq!((e.0[3], m.0[3]), (1.0, 0.0));
        // The subnormal range: within 2 ulp of libm there too (a subnormal ulp is 2⁻¹⁰⁷⁴).
        let (d, x) = worst(false, &arguments(-745.0, -708.0, 20_000));
        assert!(d <= BOUND_ULP, "exp near underflow: {d} ulp at x = {x:e}");
        let (d, x) = worst(false, &arguments(700.0, 709.7, 20_000));
        assert!(d <= BOUND_ULP, "exp near overflow: {d} ulp at x = {x:e}");
    }

    #[test]
    fn the_split_constants_are_ln2() {
        // The low part is the remainder of the high one, to within LN_2's own rounding
        // (half an ulp of ln 2, 5.6e-17): the pair carries more bits than LN_2 does.
        let remainder = std::f64::consts::LN_2 - LN2_HI; // exact (Sterbenz)
        assert!((remainder - LN2_LO).abs() <= 0.5 * f64::EPSILON * 0.5);
        // 32 significant bits in the high part: k·LN2_HI is exact for |k| < 2²¹.
        assert_eq!(LN2_HI.to_bits() & ((1 << 21) - 1), 0);
        assert_eq!(LN2_HI + LN2_LO, std::f64::consts::LN_2);
    }
}
