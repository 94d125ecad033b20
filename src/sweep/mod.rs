//! Sweeps before and while they run: the grid ([`grid`]), the plan of (point, model) items
//! ([`plan`]), their execution on a backend ([`engine`]) into typed records ([`record`]), what a
//! sweep will cost ([`cost`]) and how it splits into shards ([`shard`]). It never formats text
//! and never touches a results folder (the output room's work), nor runs a whole study (the
//! study room's); it imports neither.

pub mod cost;
pub mod engine;
pub mod grid;
pub mod plan;
pub mod record;
pub mod refine;
pub mod shard;

pub use cost::{validate, Validation};
pub use shard::{point_costs, shard_range};
