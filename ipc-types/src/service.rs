//! What travels between the planning service and its clients: plan requests and responses, and
//! weight pushes and queries. Plain data like the snapshot, written in place into loaned shared
//! memory by the sender and read there by the receiver.

use core::mem::MaybeUninit;

use bytemuck::{Pod, Zeroable};
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::{LAYOUT_VERSION, Plan, Snapshot, UnknownCode, WeightsMessage};

/// Bytes of a response's reason text (UTF-8, NUL-padded).
pub const REASON_LEN: usize = 256;

/// The monotonic clock (`CLOCK_MONOTONIC`) in nanoseconds: one clock for every process on the
/// machine, in which request deadlines are stated.
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    (t.tv_sec as u64).saturating_mul(1_000_000_000).saturating_add(t.tv_nsec as u64)
}

/// Zeroes loaned, uninitialised memory in place and returns it initialised: for wire types, whose
/// all-zero bytes are a value (`Zeroable`), without building one on the stack first (a snapshot
/// is 347 KB).
pub fn zeroed_in_place<T: Zeroable>(m: &mut MaybeUninit<T>) -> &mut T {
    // SAFETY: `T: Zeroable` means the all-zero bit pattern is a valid `T`; `write_bytes`
    // initialises every byte of the `MaybeUninit`.
    unsafe {
        core::ptr::write_bytes(m.as_mut_ptr(), 0, 1);
        m.assume_init_mut()
    }
}

/// Writes `text` into a reason field, cut at a character boundary to fit, NUL-padded.
pub fn write_reason(out: &mut [u8; REASON_LEN], text: &str) {
    let mut end = text.len().min(REASON_LEN);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&text.as_bytes()[..end]);
    out[end..].fill(0);
}

/// The text of a reason field (up to its first NUL; invalid UTF-8 replaced).
pub fn read_reason(r: &[u8; REASON_LEN]) -> String {
    let end = r.iter().position(|&b| b == 0).unwrap_or(REASON_LEN);
    String::from_utf8_lossy(&r[..end]).into_owned()
}

/// Formats into a reason field without allocating (the service's own path does not allocate).
pub struct ReasonWriter<'a> {
    out: &'a mut [u8; REASON_LEN],
    len: usize,
}

impl<'a> ReasonWriter<'a> {
    pub fn new(out: &'a mut [u8; REASON_LEN]) -> Self {
        out.fill(0);
        ReasonWriter { out, len: 0 }
    }
}

impl core::fmt::Write for ReasonWriter<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let room = REASON_LEN - self.len;
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.out[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        Ok(())
    }
}

/// A plan request.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, ZeroCopySend)]
pub struct PlanRequest {
    /// [`LAYOUT_VERSION`] of the writer.
    pub layout_version: u32,
    pub _pad: u32,
    /// What the answer may take, µs, from when the service receives the request (time spent
    /// waiting behind other requests counts).
    pub budget_us: u64,
    /// The client's own deadline on [`monotonic_ns`], or 0 for none: a request received past it
    /// is answered [`PlanOutcome::Expired`] at once.
    pub deadline_ns: u64,
    /// Which vehicle (or stream of requests) this is: the episode log groups requests by it.
    pub stream: u64,
    pub snapshot: Snapshot,
}

impl PlanRequest {
    /// Sets the header of a zeroed request: this layout version, the budget, no deadline.
    pub fn init(&mut self, budget_us: u64) {
        self.layout_version = LAYOUT_VERSION;
        self.snapshot.layout_version = LAYOUT_VERSION;
        self.budget_us = budget_us;
    }
}

macro_rules! wire_code {
    ($(#[$m:meta])* $name:ident, $what:literal { $($(#[$vm:meta])* $variant:ident = $v:literal => $text:literal),* $(,)? }) => {
        $(#[$m])*
        #[repr(u8)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name { $($(#[$vm])* $variant = $v),* }
        impl $name {
            pub const ALL: &'static [$name] = &[$($name::$variant),*];
            pub fn from_code(value: u8) -> Result<Self, UnknownCode> {
                match value {
                    $($v => Ok($name::$variant),)*
                    _ => Err(UnknownCode { what: $what, value }),
                }
            }
            pub const fn code(self) -> u8 { self as u8 }
            pub const fn name(self) -> &'static str {
                match self { $($name::$variant => $text),* }
            }
        }
    };
}

wire_code!(
    /// How the service answered a plan request.
    PlanOutcome, "plan outcome" {
        /// A plan (see its status and `cut` for what the budget allowed).
        Planned = 0 => "planned",
        /// Refused at once: the queue of waiting requests was full.
        Busy = 1 => "busy",
        /// Refused: the client's deadline had passed, or the budget was spent waiting.
        Expired = 2 => "expired",
        /// Refused: the request or its snapshot is malformed (the reason says how).
        Invalid = 3 => "invalid",
        /// The planner could not plan (the reason says why).
        Failed = 4 => "failed",
        /// No plan by the deadline: the budget ended before the behaviour stage had a candidate.
        Late = 5 => "late",
    }
);

/// The answer to a [`PlanRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, ZeroCopySend)]
pub struct PlanResponse {
    /// [`LAYOUT_VERSION`] of the writer.
    pub layout_version: u32,
    /// [`PlanOutcome`] code.
    pub outcome: u8,
    pub _pad: [u8; 3],
    /// When the service received the request and when it sent this, on [`monotonic_ns`].
    pub received_ns: u64,
    pub sent_ns: u64,
    /// The planning thread's time on a CPU and its time runnable but waiting for one while it
    /// planned this request, ns (0 where the kernel does not say): with `sent_ns −
    /// received_ns` they tell a slow plan from a planner held off the CPU.
    pub planner_cpu_ns: u64,
    pub planner_waited_ns: u64,
    /// The planning thread's major page faults while it planned this request (each a read
    /// from disk, slept through: a page the process had not locked in memory).
    pub planner_major_faults: u64,
    /// Why, for anything but `Planned`: UTF-8, NUL-padded ([`read_reason`]).
    pub reason: [u8; REASON_LEN],
    /// The plan, for `Planned`.
    pub plan: Plan,
}

impl PlanResponse {
    pub fn outcome(&self) -> Result<PlanOutcome, UnknownCode> {
        PlanOutcome::from_code(self.outcome)
    }
}

wire_code!(
    /// What a [`WeightsRequest`] asks.
    WeightsOp, "weights op" {
        /// Replace the weights with the message's, if they are valid and newer.
        Push = 0 => "push",
        /// Only tell the current ones.
        Query = 1 => "query",
    }
);

/// A weights push or query.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, ZeroCopySend)]
pub struct WeightsRequest {
    /// [`LAYOUT_VERSION`] of the writer.
    pub layout_version: u32,
    /// [`WeightsOp`] code.
    pub op: u8,
    pub _pad: [u8; 3],
    pub weights: WeightsMessage,
}

wire_code!(
    /// How the service answered a [`WeightsRequest`].
    WeightsOutcome, "weights outcome" {
        /// Pushed weights accepted: they are the current ones now.
        Accepted = 0 => "accepted",
        /// Pushed weights refused (the reason says why); the current ones are unchanged.
        Rejected = 1 => "rejected",
        /// The answer to a query.
        Current = 2 => "current",
    }
);

/// The answer to a [`WeightsRequest`], with the weights current after it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, ZeroCopySend)]
pub struct WeightsResponse {
    /// [`LAYOUT_VERSION`] of the writer.
    pub layout_version: u32,
    /// [`WeightsOutcome`] code.
    pub outcome: u8,
    pub _pad: [u8; 3],
    pub reason: [u8; REASON_LEN],
    pub current: WeightsMessage,
}

impl WeightsResponse {
    pub fn outcome(&self) -> Result<WeightsOutcome, UnknownCode> {
        WeightsOutcome::from_code(self.outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::fmt::Write;

    #[test]
    fn reasons_are_cut_at_character_boundaries_and_read_back() {
        let mut r = [0xffu8; REASON_LEN];
        write_reason(&mut r, "lane 3: too short");
        assert_eq!(read_reason(&r), "lane 3: too short");
        let long = "é".repeat(200);
        write_reason(&mut r, &long);
        assert_eq!(read_reason(&r), "é".repeat(128));
        let mut r = [0u8; REASON_LEN];
        let mut w = ReasonWriter::new(&mut r);
        write!(w, "{} of {}", 3, "é".repeat(200)).unwrap();
        let text = read_reason(&r);
        assert!(text.starts_with("3 of é") && text.len() <= REASON_LEN, "{text}");
    }

    #[test]
    fn a_zeroed_request_in_place_is_a_value() {
        let mut m = Box::new(MaybeUninit::<PlanRequest>::uninit());
        let r = zeroed_in_place(&mut m);
        r.init(5000);
        assert_eq!((r.layout_version, r.snapshot.layout_version, r.budget_us), (LAYOUT_VERSION, LAYOUT_VERSION, 5000));
        assert!(r.snapshot.lanes.is_empty());
    }

    #[test]
    fn the_clock_moves_forward() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
    }
}
