//! Every WGSL shader parses and validates with naga (the compiler wgpu uses), with no GPU at
//! all; and the kernel's `JobHeader` has the layout of the Rust struct it reads.

use flexsweep::backend::gpu::kernel_source;
use flexsweep::backend::packed::{wgsl_prelude, JobHeader};
use naga::valid::{Capabilities, ValidationFlags, Validator};

fn validate(name: &str, source: &str) -> naga::Module {
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
    // The default capabilities: what a plain WebGPU device offers (no f64, no extensions).
    Validator::new(ValidationFlags::all(), Capabilities::default())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
    module
}

#[test]
fn every_shader_parses_and_validates() {
    let mut n = 0;
    for entry in std::fs::read_dir("shaders").expect("shaders/") {
        let path = entry.expect("dir entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
            continue;
        }
        let text = std::fs::read_to_string(&path).expect("read shader");
        // Shaders use the layout constants of src/backend/packed.rs.
        validate(
            &path.display().to_string(),
            &format!("{}\n{text}", wgsl_prelude()),
        );
        n += 1;
    }
    assert!(n >= 1, "no shaders found");
}

#[test]
fn kernel_header_layout_matches_rust() {
    let source = kernel_source();
    let module = validate("kernel", &source);
    let mut layouter = naga::proc::Layouter::default();
    layouter
        .update(module.to_ctx())
        .expect("layout of the kernel's types");
    let (handle, _) = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some("JobHeader"))
        .expect("JobHeader in the kernel");
    assert_eq!(
        layouter[handle].size as usize,
        std::mem::size_of::<JobHeader>(),
        "WGSL JobHeader and Rust JobHeader differ in size"
    );
    // Field by field: every member's offset is 4 * its index in the Rust struct's order.
    if let naga::TypeInner::Struct { members, .. } = &module.types[handle].inner {
        let names: Vec<&str> = members.iter().filter_map(|m| m.name.as_deref()).collect();
        assert_eq!(
            names,
            [
                "ndof",
                "n_joints",
                "mode",
                "profile",
                "foreshortening",
                "n_segments",
                "tf_segment",
                "max_steps",
                "total_steps",
                "params_base",
                "table_base",
                "pad",
                "link_base",
                "link_dim",
                "link_e_off",
                "link_points",
                "link_curv",
                "seg_steps",
                "seg_piece"
            ]
        );
        let h = JobHeader {
            ..bytemuck::Zeroable::zeroed()
        };
        let base = &h as *const JobHeader as usize;
        let rust_offsets = [
            &h.ndof as *const u32 as usize,
            &h.n_joints as *const u32 as usize,
            &h.mode as *const u32 as usize,
            &h.profile as *const u32 as usize,
            &h.foreshortening as *const u32 as usize,
            &h.n_segments as *const u32 as usize,
            &h.tf_segment as *const u32 as usize,
            &h.max_steps as *const u32 as usize,
            &h.total_steps as *const u32 as usize,
            &h.params_base as *const u32 as usize,
            &h.table_base as *const u32 as usize,
            &h.pad as *const u32 as usize,
            h.link_base.as_ptr() as usize,
            h.link_dim.as_ptr() as usize,
            h.link_e_off.as_ptr() as usize,
            h.link_points.as_ptr() as usize,
            h.link_curv.as_ptr() as usize,
            h.seg_steps.as_ptr() as usize,
            h.seg_piece.as_ptr() as usize,
        ];
        for (m, r) in members.iter().zip(rust_offsets) {
            assert_eq!(m.offset as usize, r - base, "member {:?}", m.name);
        }
    } else {
        panic!("JobHeader is not a struct");
    }
}
