//! What only the WGSL compute kernels (`generate.wgsl`, `brush.wgsl`, `edit.wgsl`) have to show:
//! they validate with naga and spell the bit-pattern constants as Rust does. The kernels against
//! the CPU reference (generation and brush, bit for bit) are one body for both GPU backends in
//! `tests/tests/compute.rs` of the cross-backend test crate (`compute_wgpu::*`), with the
//! wgpu-only diagnostic `without_the_contraction_barrier_wgpu`.

use render_wgpu::compute::{
    kernel_constants, validate_wgsl, GenUniform, BRUSH_WGSL, GENERATE_WGSL,
};
use terrain_core::reference::brush::BrushUniform;

#[test]
fn compute_shaders_validate_with_naga() {
    let generate = render_wgpu::compute::generate_source(GENERATE_WGSL);
    let edit = render_wgpu::compute::edit_source();
    let brush = render_wgpu::compute::brush_source(BRUSH_WGSL);
    for (name, text) in [
        ("generate.wgsl", generate.as_str()),
        ("brush.wgsl", brush.as_str()),
        ("edit.wgsl", edit.as_str()),
    ] {
        if let Err(e) = validate_wgsl(name, text) {
            panic!("{e}");
        }
    }
    // The validator must be able to fail.
    assert!(validate_wgsl("bad", "fn f() -> u32 { return 1.0; }").is_err());
}

#[test]
fn bit_pattern_constants_match_rust_and_the_shaders() {
    for (name, bits, value) in kernel_constants() {
        assert_eq!(bits, value.to_bits(), "{name}");
        let lit = format!("{name}: u32 = {bits:#010x}u;");
        assert!(
            GENERATE_WGSL.contains(&lit) || BRUSH_WGSL.contains(&lit),
            "no `{lit}` in the WGSL"
        );
    }
    assert_eq!(std::mem::size_of::<GenUniform>(), 192);
    assert_eq!(std::mem::size_of::<BrushUniform>(), 80);
}
