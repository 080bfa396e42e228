//! The scalar the trajectory stage computes in.
//!
//! Values and hand-written gradients are generic over [`Real`]: on `f64` they are the planner's
//! fast path; on [`Dual64`] (a forward-mode dual number) the same gradient code yields its own
//! directional derivative, which is an exact Hessian–vector product. Branches (which disc is
//! nearest, whether a limit is violated) are decided on the real part, so both agree.

use num_dual::DualNum;

pub use num_dual::Dual64;

/// `f64` or a dual number over `f64`.
pub trait Real: DualNum<Primitive = f64> + Copy {
    /// The real part.
    #[inline(always)]
    fn val(self) -> f64 {
        self.re()
    }
}

impl<T: DualNum<Primitive = f64> + Copy> Real for T {}

#[inline(always)]
pub fn c<T: Real>(x: f64) -> T {
    T::from(x)
}

// The helpers below choose by arithmetic on the sign bit, not by branches: the behaviour stage
// evaluates them on signs that flip from candidate to candidate, where a branch is mispredicted
// half the time (branches here cost the full costing loop 25 %). Products with 0 and ±1 are
// exact, so the values are those of the branching forms, bit for bit.

/// `max(0, x)²` and its derivative `2·max(0, x)`.
#[inline(always)]
pub fn viol2<T: Real>(x: T) -> (T, T) {
    let (p, _) = positive(x);
    (p * p, p * 2.0)
}

/// `max(0, x)` and its (sub)derivative (1 at +0, 0 at −0), for finite `x` (an infinite one times 0 is NaN:
/// callers keep infinities out, as the speed family does for a lane without a limit).
#[inline(always)]
pub fn positive<T: Real>(x: T) -> (T, f64) {
    debug_assert!(x.val().is_finite(), "positive({})", x.val());
    // From the sign bit (a bit copy): 1 for x ≥ +0, 0 for x ≤ −0.
    let on = 0.5 + 0.5 * 1f64.copysign(x.val());
    (x * on, on)
}

/// `|x|` and its (sub)derivative (at ±0 the one-sided one of that sign).
#[inline(always)]
pub fn abs<T: Real>(x: T) -> (T, f64) {
    let r = x.val();
    // From the sign bit (a bit copy, where an `if` on the sign compiles to branches).
    let sign = 1f64.copysign(r);
    (x * sign, sign)
}

/// The real parts of an array.
#[inline(always)]
pub fn vals<T: Real, const N: usize>(x: &[T; N]) -> [f64; N] {
    std::array::from_fn(|i| x[i].val())
}

/// An array of constants.
#[inline(always)]
pub fn lift<T: Real, const N: usize>(x: &[f64; N]) -> [T; N] {
    std::array::from_fn(|i| T::from(x[i]))
}

/// `(sin x, cos x)`, by their series for the small angles a heading turns through in a step.
#[inline(always)]
pub fn small_sin_cos<T: Real>(x: T) -> (T, T) {
    let ax = x.val().abs();
    if ax < 0.1 {
        // Truncation below 0.1⁹/9! ≈ 3e-15.
        let x2 = x * x;
        let s = x
            * (c::<T>(1.0) - x2 * (1.0 / 6.0) * (c::<T>(1.0) - x2 * (1.0 / 20.0) * (c::<T>(1.0) - x2 * (1.0 / 42.0))));
        let cs = c::<T>(1.0)
            - x2 * 0.5
                * (c::<T>(1.0)
                    - x2 * (1.0 / 12.0) * (c::<T>(1.0) - x2 * (1.0 / 30.0) * (c::<T>(1.0) - x2 * (1.0 / 56.0))));
        (s, cs)
    } else if ax < 0.3 {
        // Truncation below 0.3¹³/13! ≈ 3e-17.
        let x2 = x * x;
        let s = x
            * (c::<T>(1.0)
                - x2 * (1.0 / 6.0)
                    * (c::<T>(1.0)
                        - x2 * (1.0 / 20.0)
                            * (c::<T>(1.0)
                                - x2 * (1.0 / 42.0)
                                    * (c::<T>(1.0) - x2 * (1.0 / 72.0) * (c::<T>(1.0) - x2 * (1.0 / 110.0))))));
        let cs = c::<T>(1.0)
            - x2 * 0.5
                * (c::<T>(1.0)
                    - x2 * (1.0 / 12.0)
                        * (c::<T>(1.0)
                            - x2 * (1.0 / 30.0)
                                * (c::<T>(1.0)
                                    - x2 * (1.0 / 56.0)
                                        * (c::<T>(1.0) - x2 * (1.0 / 90.0) * (c::<T>(1.0) - x2 * (1.0 / 132.0))))));
        (s, cs)
    } else {
        x.sin_cos()
    }
}
