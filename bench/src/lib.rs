//! Benchmark workloads, shared by the `bench` binary and the tests that check their shape, and
//! the service latency benchmark.

pub mod latency;
pub mod workloads;
