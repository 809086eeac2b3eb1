//! Running one simulation of a checked spec: a [`RunRequest`] names the test, its condition
//! values, the full parameter point and the seed; a backend turns it into responses.
//! The built-in backend lowers the request into a [`crate::dem::Scene`].

pub mod builtin;

use crate::check::{Spec, Val};
use indexmap::IndexMap;
use serde::Serialize;

/// One simulation to run. Values in SI.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunRequest {
    pub test: String,
    /// One value per condition of the test, in the test's order.
    pub conditions: Vec<(String, f64)>,
    /// A value for every parameter of the spec.
    pub point: IndexMap<String, f64>,
    pub seed: u64,
    pub fidelity: String,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RequestError {
    #[error("unknown test `{0}`")]
    UnknownTest(String),
    #[error("unknown parameter `{0}`")]
    UnknownParameter(String),
    #[error("parameter `{name}` = {value} lies outside its range {low} .. {high}")]
    OutOfRange {
        name: String,
        value: f64,
        low: f64,
        high: f64,
    },
    #[error("test `{test}` has no condition `{name}`")]
    UnknownCondition { test: String, name: String },
    #[error("condition `{name}` = {value} is not a finite value")]
    ConditionValue { name: String, value: f64 },
    #[error("unknown fidelity `{0}`")]
    UnknownFidelity(String),
}

/// The default parameter point: each parameter's fixed value, else its mid-range.
pub fn default_point(spec: &Spec) -> IndexMap<String, f64> {
    spec.parameters
        .iter()
        .map(|(n, p)| (n.clone(), p.fixed.unwrap_or(0.5 * (p.low + p.high))))
        .collect()
}

/// A request for `test` with overrides: `set` parameter values (SI) and `at` condition
/// values (SI, any finite value, declared or not); unspecified conditions take their
/// first value.
pub fn request(
    spec: &Spec,
    test: &str,
    set: &[(String, f64)],
    at: &[(String, f64)],
    seed: u64,
    fidelity: &str,
) -> Result<RunRequest, RequestError> {
    let t = spec
        .tests
        .get(test)
        .ok_or_else(|| RequestError::UnknownTest(test.to_string()))?;
    if !spec.fidelities.contains_key(fidelity) {
        return Err(RequestError::UnknownFidelity(fidelity.to_string()));
    }
    let mut point = default_point(spec);
    for (name, value) in set {
        let p = spec
            .parameters
            .get(name)
            .ok_or_else(|| RequestError::UnknownParameter(name.clone()))?;
        if !(p.low..=p.high).contains(value) {
            return Err(RequestError::OutOfRange {
                name: name.clone(),
                value: *value,
                low: p.low,
                high: p.high,
            });
        }
        point.insert(name.clone(), *value);
    }
    for (name, _) in at {
        if !t.conditions.contains_key(name) {
            return Err(RequestError::UnknownCondition {
                test: test.to_string(),
                name: name.clone(),
            });
        }
    }
    let mut conditions = Vec::new();
    for (name, c) in &t.conditions {
        let given = at.iter().find(|(n, _)| n == name).map(|(_, v)| *v);
        // A derived condition not given follows from the conditions before it.
        let derived = c
            .derived
            .as_ref()
            .filter(|_| given.is_none())
            .and_then(|e| {
                let known = |n: &str| conditions.iter().find(|(m, _)| m == n).map(|(_, x)| *x);
                e.eval(&|_| None, &known)
                    .map(crate::check::round_expression)
            });
        let v = derived.or(given).unwrap_or(c.values[0]);
        // Any finite value: a condition's list is what the design runs, not a limit on
        // what a single run may try (`calib sim --condition plate_d=24mm`).
        if !v.is_finite() {
            return Err(RequestError::ConditionValue {
                name: name.clone(),
                value: v,
            });
        }
        conditions.push((name.clone(), v));
    }
    Ok(RunRequest {
        test: test.to_string(),
        conditions,
        point,
        seed,
        fidelity: fidelity.to_string(),
    })
}

/// The value of a spec value under a request.
pub fn resolve(v: &Val, req: &RunRequest) -> f64 {
    v.eval(&|p| req.point.get(p).copied(), &|c| {
        req.conditions.iter().find(|(n, _)| n == c).map(|(_, x)| *x)
    })
    .unwrap_or(f64::NAN)
}

pub mod campaign;
pub mod execute;
pub mod external;
pub mod liggghts;
pub mod recorded;
pub mod slurm;
pub mod store;
