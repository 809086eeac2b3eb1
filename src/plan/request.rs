//! A run request: the test, its condition values, the full parameter point, the seed
//! and the fidelity of one simulation. The planner makes them (its designs' points become
//! requests); the backends in [`crate::run`] turn them into responses.

use crate::check::{Expr, Spec, Val};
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
    /// A spec value names a parameter or condition the request has no value for (a
    /// request made by hand or read from an old record).
    #[error("the request has no value for {0}")]
    Unresolved(String),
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

/// The value of a spec value under a request; an error names the parameter or condition
/// the request lacks.
pub fn resolve(v: &Val, req: &RunRequest) -> Result<f64, RequestError> {
    let param = |p: &str| req.point.get(p).copied();
    let condition = |c: &str| req.conditions.iter().find(|(n, _)| n == c).map(|(_, x)| *x);
    v.eval(&param, &condition).ok_or_else(|| {
        RequestError::Unresolved(match v {
            Val::Param(p) => format!("parameter `{p}`"),
            Val::Condition(c) => format!("condition `{c}`"),
            Val::Expr(e) => missing_in(e, &param, &condition)
                .unwrap_or_else(|| "a name in an expression".to_string()),
            Val::Fixed(_) => "a fixed value".to_string(),
        })
    })
}

/// [`resolve`] for each of three values (a position, a size).
pub fn resolve3(v: &[Val; 3], req: &RunRequest) -> Result<[f64; 3], RequestError> {
    Ok([
        resolve(&v[0], req)?,
        resolve(&v[1], req)?,
        resolve(&v[2], req)?,
    ])
}

/// The first parameter or condition of `e` without a value.
fn missing_in(
    e: &Expr,
    param: &dyn Fn(&str) -> Option<f64>,
    condition: &dyn Fn(&str) -> Option<f64>,
) -> Option<String> {
    let first = |xs: &[&Expr]| xs.iter().find_map(|x| missing_in(x, param, condition));
    match e {
        Expr::Num(_) => None,
        Expr::Param(p) => param(p).is_none().then(|| format!("parameter `{p}`")),
        Expr::Condition(c) => condition(c).is_none().then(|| format!("condition `{c}`")),
        Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) => {
            first(&[a.as_ref(), b.as_ref()])
        }
        Expr::Neg(a) | Expr::Sqrt(a) => missing_in(a, param, condition),
        Expr::Min(xs) | Expr::Max(xs) => xs.iter().find_map(|x| missing_in(x, param, condition)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 18: a value naming a parameter the request lacks is an error naming it, not NaN.
    #[test]
    fn resolve_names_what_the_request_lacks() {
        let req = RunRequest {
            test: "t".into(),
            conditions: vec![("h".into(), 0.1)],
            point: [("a".to_string(), 2.0)].into_iter().collect(),
            seed: 1,
            fidelity: "full".into(),
        };
        let expr = |e| Val::Expr(Box::new(e));
        let p = |n: &str| Box::new(Expr::Param(n.into()));
        assert_eq!(resolve(&Val::Param("a".into()), &req), Ok(2.0));
        assert_eq!(resolve(&Val::Condition("h".into()), &req), Ok(0.1));
        assert_eq!(
            resolve(&Val::Param("b".into()), &req),
            Err(RequestError::Unresolved("parameter `b`".into()))
        );
        assert_eq!(
            resolve(&Val::Condition("d".into()), &req),
            Err(RequestError::Unresolved("condition `d`".into()))
        );
        assert_eq!(
            resolve(&expr(Expr::Mul(p("a"), p("z"))), &req),
            Err(RequestError::Unresolved("parameter `z`".into()))
        );
        assert_eq!(resolve(&expr(Expr::Add(p("a"), p("a"))), &req), Ok(4.0));
    }
}
