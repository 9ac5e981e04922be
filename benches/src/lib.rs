//! Benchmarks live in `benches/backends.rs` (`cargo bench -p isoterra-benches`); the full thesis
//! benchmark on the real world sizes is `isoterra bench` (see docs/BENCHMARKS.md).
