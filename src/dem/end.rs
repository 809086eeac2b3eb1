//! How a run ends, beyond its maximum time: settled where it is measured (the RMS speed of
//! the particles in a region), a response that has stopped changing, and a sink that
//! removes particles lost below the scene. Driven through
//! [`super::engine::Simulation::run_until`]; pure computation, no I/O.

use super::engine::Simulation;
use super::pack::{Bad, Pack, Reader};
use super::response::Region;
use super::snapshot::Snapshot;
use std::collections::VecDeque;

/// Where particles are removed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sink {
    /// Bodies whose centre of mass falls below this height (m).
    Below(f64),
    /// Bodies whose centre of mass enters this region.
    Region(Region),
}

impl Sink {
    fn takes(&self, x: &[f64; 3]) -> bool {
        match self {
            Sink::Below(z) => x[2] < *z,
            Sink::Region(r) => r.contains(x),
        }
    }
}

/// Settled when the specific translational kinetic energy (J/kg, half the mean square
/// speed) of the bodies whose centre lies in `regions` (all bodies when empty) stays below
/// `threshold` for `window` seconds, all factories finished. A region holding no body
/// counts as still.
#[derive(Clone, Debug, PartialEq)]
pub struct SettleIn {
    pub threshold: f64,
    pub window: f64,
    pub regions: Vec<Region>,
}

/// A response of the current state: `None` when it cannot be measured yet.
pub type Measure<'a> = Box<dyn FnMut(&Snapshot) -> Option<f64> + Send + 'a>;

/// Converged when `measure`, taken about every `every` seconds (at the first millisecond
/// check after), has stayed within `within` (its largest minus its smallest value) over
/// at least the last `over` seconds, all factories finished.
pub struct Converge<'a> {
    pub measure: Measure<'a>,
    pub within: f64,
    pub over: f64,
    pub every: f64,
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ended {
    /// At its end time, with no criterion to end it earlier.
    EndTime,
    /// Settled (where it is measured).
    Settled,
    /// The response stopped changing.
    Converged,
    /// At its maximum time, its settle or convergence criterion unmet.
    Unsettled,
}

/// The end criteria of one run and what they saw.
pub struct End<'a> {
    pub settle: Option<SettleIn>,
    pub converge: Option<Converge<'a>>,
    pub sink: Option<Sink>,
    since: Option<f64>,
    history: VecDeque<(f64, f64)>,
    next_measure: f64,
    ended: Option<Ended>,
    /// Bodies the sink removed, and their mass (kg).
    pub removed: usize,
    pub removed_mass: f64,
}

impl<'a> End<'a> {
    pub fn new(
        settle: Option<SettleIn>,
        converge: Option<Converge<'a>>,
        sink: Option<Sink>,
    ) -> End<'a> {
        End {
            settle,
            converge,
            sink,
            since: None,
            history: VecDeque::new(),
            next_measure: 0.0,
            ended: None,
            removed: 0,
            removed_mass: 0.0,
        }
    }

    /// What the criteria have seen so far, as bytes (for a checkpoint of the run).
    pub fn checkpoint(&self) -> Vec<u8> {
        let mut w = Vec::new();
        (self.since, &self.history, self.next_measure).put(&mut w);
        (self.ended.map(|e| e as u8), self.removed, self.removed_mass).put(&mut w);
        w
    }

    /// Continues from [`End::checkpoint`]'s bytes.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<(), Bad> {
        let mut r = Reader::new(bytes);
        (self.since, self.history, self.next_measure) = Pack::get(&mut r)?;
        let ended: Option<u8>;
        (ended, self.removed, self.removed_mass) = Pack::get(&mut r)?;
        self.ended = match ended {
            None => None,
            Some(e) => Some(
                [
                    Ended::EndTime,
                    Ended::Settled,
                    Ended::Converged,
                    Ended::Unsettled,
                ]
                .into_iter()
                .find(|x| *x as u8 == e)
                .ok_or_else(|| Bad(format!("{e} is not an end")))?,
            ),
        };
        r.finish()
    }

    /// Whether there is anything to check (else the engine's own end suffices).
    pub fn is_active(&self) -> bool {
        self.settle.is_some() || self.converge.is_some() || self.sink.is_some()
    }

    /// How the run ended, once it has: `Unsettled` when a criterion was set but the run
    /// reached its end time.
    pub fn ended(&self) -> Ended {
        match self.ended {
            Some(e) => e,
            None if self.settle.is_some() || self.converge.is_some() => Ended::Unsettled,
            None => Ended::EndTime,
        }
    }

    /// One check (the engine calls it every millisecond): applies the sink, then says
    /// whether the run may stop.
    pub fn check(&mut self, sim: &mut Simulation) -> bool {
        if let Some(sink) = self.sink {
            let (n, m) = sim.remove_bodies(&|b| sink.takes(&b.position.into()));
            self.removed += n;
            self.removed_mass += m;
        }
        if !sim.factories_done() {
            self.since = None;
            self.history.clear();
            return false;
        }
        let t = sim.time();
        if let Some(s) = &self.settle {
            let (mut e, mut m) = (0.0, 0.0);
            for b in sim.body_states() {
                let x: [f64; 3] = b.position.into();
                if s.regions.is_empty() || s.regions.iter().any(|r| r.contains(&x)) {
                    e += 0.5 * b.mass * b.velocity.norm_squared();
                    m += b.mass;
                }
            }
            let specific = if m > 0.0 { e / m } else { 0.0 };
            if specific >= s.threshold {
                self.since = None;
            } else if t - *self.since.get_or_insert(t) >= s.window {
                self.ended = Some(Ended::Settled);
                return true;
            }
        }
        if let Some(c) = &mut self.converge {
            if t + 1e-12 < self.next_measure {
                return false;
            }
            self.next_measure = t + c.every;
            match (c.measure)(&sim.snapshot()) {
                Some(v) if v.is_finite() => self.history.push_back((t, v)),
                _ => self.history.clear(),
            }
            // Keep the newest sample at least `over` old, and all after it.
            while self.history.get(1).is_some_and(|(t1, _)| t - t1 >= c.over) {
                self.history.pop_front();
            }
            let span = self.history.back().map_or(0.0, |b| b.0)
                - self.history.front().map_or(0.0, |f| f.0);
            let (lo, hi) = self
                .history
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, v)| {
                    (lo.min(*v), hi.max(*v))
                });
            if span >= c.over && hi - lo <= c.within {
                self.ended = Some(Ended::Converged);
                return true;
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_end_without_criteria_ends_at_its_time() {
        let e = End::new(None, None, Some(Sink::Below(0.0)));
        assert!(e.is_active());
        assert_eq!(e.ended(), Ended::EndTime);
        let e = End::new(
            Some(SettleIn {
                threshold: 1e-5,
                window: 0.1,
                regions: Vec::new(),
            }),
            None,
            None,
        );
        assert_eq!(e.ended(), Ended::Unsettled, "not yet settled at the end");
    }

    #[test]
    fn a_sink_takes_what_is_below_or_inside() {
        assert!(Sink::Below(0.0).takes(&[0.0, 0.0, -1e-6]));
        assert!(!Sink::Below(0.0).takes(&[0.0, 0.0, 0.0]));
        let r = Sink::Region(Region::Box {
            min: [0.0; 3],
            max: [1.0; 3],
        });
        assert!(r.takes(&[0.5, 0.5, 0.5]) && !r.takes(&[1.5, 0.5, 0.5]));
    }
}
