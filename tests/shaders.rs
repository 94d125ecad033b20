//! Every WGSL shader parses and validates with naga (the compiler wgpu uses), with no GPU at
//! all, for each model structure of the agreement grid; and the kernel's header word offsets
//! name the Rust header's fields.

use flexsweep::backend::gpu::kernel_source;
use flexsweep::backend::packed::{
    pack, wgsl_prelude, wgsl_structure, wgsl_tables, JobHeader, Structure, TableBinding,
    H_MAX_STEPS, H_N_SEGMENTS, H_SEG_PIECE, H_SEG_STEPS, H_TABLE_BASE, H_TF_SEGMENT, H_WORDS,
    MAX_SEGMENTS,
};
use flexsweep::simulate::Scenario;
use naga::valid::{Capabilities, ValidationFlags, Validator};

mod common;
use common::paper_with;

fn validate(name: &str, source: &str) -> naga::Module {
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
    // The default capabilities: what a plain WebGPU device offers (no f64, no extensions).
    Validator::new(ValidationFlags::all(), Capabilities::default())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
    module
}

/// Structures of every kind the kernel is compiled for: rigid, modal, full FE (the loop
/// Cholesky), open loop, pd, prescribed (an empty state for RR), no foreshortening.
fn structures() -> Vec<(String, Structure)> {
    let modal = [("arm.links.0.modes", "2"), ("arm.links.1.modes", "2")];
    let with = |more: &[(&'static str, &'static str)]| {
        let mut v = modal.to_vec();
        v.extend_from_slice(more);
        v
    };
    let cases: Vec<(Scenario, &str)> = vec![
        (paper_with(&modal), "RR"),
        (paper_with(&modal), "FF"),
        (paper_with(&with(&[("arm.foreshortening", "false")])), "RF"),
        (
            paper_with(&with(&[
                ("actuation.mode", "pd"),
                ("actuation.kp", "50"),
                ("actuation.kd", "2"),
            ])),
            "FR",
        ),
        (paper_with(&with(&[("actuation.mode", "prescribed")])), "FF"),
        (paper_with(&[("actuation.mode", "prescribed")]), "RR"),
        (paper_with(&[]), "FF"),
        // exact links: full FE, modal prescribed, one exact beside a floating link
        (
            paper_with(&[
                ("arm.links.0.kinematics", "exact"),
                ("arm.links.1.kinematics", "exact"),
            ]),
            "FF",
        ),
        (
            paper_with(&with(&[
                ("arm.links.0.kinematics", "exact"),
                ("arm.links.1.kinematics", "exact"),
                ("actuation.mode", "prescribed"),
            ])),
            "FF",
        ),
        (paper_with(&[("arm.links.1.kinematics", "exact")]), "RF"),
    ];
    cases
        .iter()
        .map(|(s, m)| {
            let h = pack(s, m).expect("pack").header;
            (format!("{m} {}", h.structure().describe()), h.structure())
        })
        .collect()
}

#[test]
fn every_shader_parses_and_validates_for_every_structure() {
    let structures = structures();
    let mut n = 0;
    for entry in std::fs::read_dir("shaders").expect("shaders/") {
        let path = entry.expect("dir entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
            continue;
        }
        let text = std::fs::read_to_string(&path).expect("read shader");
        // Shaders use the layout constants of src/backend/packed.rs and a structure's.
        for (name, s) in &structures {
            for (shared, tables) in [
                (false, TableBinding::Storage),
                (true, TableBinding::Uniform { vec4s: 4096 }),
            ] {
                validate(
                    &format!("{} for {name}, {tables:?}", path.display()),
                    &format!(
                        "{}\n{}\n{}\n{text}",
                        wgsl_prelude(),
                        wgsl_structure(s, shared),
                        wgsl_tables(tables)
                    ),
                );
            }
        }
        n += 1;
    }
    assert!(n >= 1, "no shaders found");
    // kernel_source is that composition.
    let (name, s) = &structures[1];
    validate(name, &kernel_source(s, false, TableBinding::Storage));
}

/// The header's words at the `H_*` offsets are the fields the kernel means by them.
#[test]
fn header_word_offsets_name_the_rust_fields() {
    let mut h: JobHeader = bytemuck::Zeroable::zeroed();
    h.n_segments = 11;
    h.tf_segment = 12;
    h.max_steps = 13;
    h.table_base = 14;
    for k in 0..MAX_SEGMENTS {
        h.seg_steps[k] = 1000 + k as u32;
        h.seg_piece[k] = 2000 + k as u32;
    }
    let w = h.words();
    assert_eq!(w.len(), H_WORDS);
    assert_eq!(
        (
            w[H_N_SEGMENTS],
            w[H_TF_SEGMENT],
            w[H_MAX_STEPS],
            w[H_TABLE_BASE]
        ),
        (11, 12, 13, 14)
    );
    for k in 0..MAX_SEGMENTS {
        assert_eq!(w[H_SEG_STEPS + k], 1000 + k as u32);
        assert_eq!(w[H_SEG_PIECE + k], 2000 + k as u32);
    }
}
