//! Fuzz target: arbitrary UTF-8 text through the config loader and the sweep planner.
//! Any outcome but a panic (or an abort) is fine; an error must be a non-empty message of bad input.

#![no_main]

use std::path::Path;

use flexsweep::config::{Config, Profile};
use flexsweep::sweep::plan::{Plan, PlanError};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The loaders take text; bytes that are not UTF-8 never reach them.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    // A directory that does not exist: a table trajectory's file is never read from the disk.
    let base_dir = Path::new("/nonexistent/flexsweep-fuzz");

    match Config::from_toml_str(text, "fuzz.toml", base_dir, &[]) {
        Ok(_) => {}
        Err(e) => {
            assert!(!e.to_string().trim().is_empty(), "empty message: {e:?}");
            assert!(e.is_bad_input(), "not bad input: {e}");
        }
    }

    match Plan::from_toml_str(text, "fuzz.toml", base_dir, &[]) {
        Ok(plan) => {
            let n = plan.n_points();
            assert!(n > 0, "a plan of no points");
            // Resolve a few points, as `sweep validate` does for all: an impossible point is a
            // point with a reason, never a panic. A table profile would read a file: skip it.
            for point in [0, n / 2, n - 1] {
                let _ = plan.grid.point(point);
                let _ = plan.coords(point);
                if plan.base.trajectory.profile != Profile::Table {
                    let _ = plan.setup(point);
                }
            }
        }
        Err(e) => {
            assert!(!e.to_string().trim().is_empty(), "empty message: {e:?}");
            if let PlanError::Config(inner) | PlanError::Model { source: inner, .. } = &e {
                assert!(inner.is_bad_input(), "not bad input: {inner}");
            }
        }
    }
});
