//! The best total found so far, shared lock-free between the search's threads, and the test
//! that a lower bound rules a candidate out against it (used by the search, the screening and
//! the evaluation alike).

use std::sync::atomic::{AtomicU64, Ordering};

/// f64 → u64 preserving order, for a lock-free shared minimum.
pub(super) fn ordered(f: f64) -> u64 {
    let b = f.to_bits();
    if b >> 63 == 0 { b | (1 << 63) } else { !b }
}

fn unordered(u: u64) -> f64 {
    if u >> 63 == 1 { f64::from_bits(u & !(1 << 63)) } else { f64::from_bits(!u) }
}

/// Whether a lower bound on a candidate's total rules it out against the best total so far.
/// The bounds are sums in other orders than the total's, so a candidate that ties the best
/// (two profiles can cost the same to the bit) may see its bound a few ulps above it: the
/// slack keeps ties costed, so the lowest id wins whichever thread found the other first.
#[inline]
pub(super) fn exceeds_best(bound: f64, best: &AtomicU64) -> bool {
    let best = unordered(best.load(Ordering::Relaxed));
    bound > best + 1e-9 * best.abs().max(bound.abs()).max(1.0)
}
