//! flexsweep: at which speeds does a light arm stop behaving like a rigid one?
//!
//! Data flows one way: [`config`] -> scenario ([`arm`], [`trajectory`], actuation) ->
//! [`simulate`] on an [`integrate`] method -> [`metrics`] and the speed-domain label; a study
//! ([`study`]) runs a plan's points ([`sweep`]) on a [`backend`] into typed results that
//! [`output`] files, tables and draws. docs/architecture.md has the rooms and the flow.

// Numeric kernels are index loops on purpose: they read like their WGSL twins.
#![allow(clippy::needless_range_loop)]

pub mod arm;
pub mod backend;
pub mod config;
pub mod integrate;
pub mod metrics;
pub mod output;
pub mod simulate;
pub mod study;
pub mod sweep;
pub mod trajectory;
