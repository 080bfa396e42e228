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

/// `max(0, x)²` and its derivative `2·max(0, x)`.
#[inline(always)]
pub fn viol2<T: Real>(x: T) -> (T, T) {
    if x.val() > 0.0 { (x * x, x * 2.0) } else { (c(0.0), c(0.0)) }
}

/// `|x|` and its (sub)derivative, 0 at 0.
#[inline(always)]
pub fn abs<T: Real>(x: T) -> (T, f64) {
    let r = x.val();
    if r > 0.0 {
        (x, 1.0)
    } else if r < 0.0 {
        (-x, -1.0)
    } else {
        (c(0.0), 0.0)
    }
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
