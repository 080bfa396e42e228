//! Benchmark workloads, shared by the `bench` binary and the tests that check their shape.

pub mod workloads;
