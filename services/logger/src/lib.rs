//! The logger service: subscribes to every pipeline topic and records it to MCAP through
//! [`recording`] (the file formats live there), split into parts if asked, until stopped.
//!
//! Modules: [`service`] (the logger process: [`run`], and [`run_until`] for a stop flag),
//! [`config`] (its settings and their command-line overrides), [`metadata`] (the `session`
//! record a recording carries).

pub mod config;
pub mod metadata;
pub mod service;

pub use service::{run, run_until, Args, Config, Error, RunReport};
