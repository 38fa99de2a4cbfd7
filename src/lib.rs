//! The `attitude` binary's work, as a library: `run` (the pipeline as three processes and its
//! summary), the configuration file, and the offline tools on recordings (`fuse`, `verify`,
//! `eval`, `plot`, `tune`, `bench`, `synth`, `import`, `export`).
//!
//! `src/main.rs` only parses the command line, calls in here and turns errors into exit codes;
//! benchmarks and tests call the same functions, so what they measure is what the commands do.

pub mod bridge;
pub mod config;
pub mod import_xbus;
pub mod offline;
pub mod run;
pub mod status;
pub mod summary;
pub mod supervisor;
pub mod units;
