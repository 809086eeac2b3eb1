//! calib: declarative, reproducible DEM parameter calibration.
//!
//! The flow, one module per phase: [`syntax`] (text → tree) → [`check`] (tree → typed
//! spec in SI, with [`diagnostics`]) → [`run`] (a run request → a simulation on the
//! [`dem`] engine) → [`doe`] and [`stats`] (designs, regression, ANOVA, optimisation).
//! Only [`cli`] touches files.
#![deny(unsafe_code)]
// No `unwrap()` outside tests: a failure is a diagnostic or an error value, never a panic.
#![deny(clippy::unwrap_used)]
#![cfg_attr(test, allow(clippy::unwrap_used))]
pub mod calibrate;
pub mod check;
pub mod cli;
pub mod csv;
pub mod dem;
pub mod diagnose;
pub mod diagnostics;
pub mod disk;
pub mod doe;
pub mod lsp;
pub mod plan;
pub mod report;
pub mod rng;
pub mod run;
pub mod span;
pub mod stats;
pub mod syntax;
pub mod units;
