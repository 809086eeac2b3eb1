//! The discrete-element engine. Pure computation: no file I/O (the CLI reads STL bytes
//! and hands them in).
//!
//! Build a [`Scene`] (SI units), then either call [`simulate`] or drive a
//! [`Simulation`] step by step. See `docs/engine.md` for the model and its conventions.
pub mod contact;
pub mod end;
pub mod engine;
pub mod geometry;
pub mod pack;
pub mod response;
pub mod rng;
pub mod scene;
pub mod shape;
pub mod snapshot;
pub mod vtk;

pub use engine::{
    simulate, simulate_until, simulate_watched, BodyState, CellIndex, Clock, Kernel, SimError,
    SimResult, Simulation, Stats,
};
pub use scene::{
    ContactModel, Factory, FactoryItem, Interaction, Material, PlacedParticle, Region, Rolling,
    RunControl, RunOptions, Scene, Settle, Shape, Template, Timestep, WallSpec,
};
