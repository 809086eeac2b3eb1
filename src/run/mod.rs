//! Running one simulation of a checked spec: a [`RunRequest`] (made by [`crate::plan`])
//! names the test, its condition values, the full parameter point and the seed; a backend
//! turns it into responses. The built-in backend lowers the request into a
//! [`crate::dem::Scene`].

pub mod builtin;

/// The request types live with the planner that makes them; re-exported here for the
/// backends' callers.
pub use crate::plan::request::{
    default_point, request, resolve, resolve3, RequestError, RunRequest,
};

pub mod campaign;
pub mod execute;
pub mod external;
pub mod liggghts;
pub mod recorded;
pub mod slurm;
pub mod store;
