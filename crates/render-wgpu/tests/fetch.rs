//! What only the WGSL storage micro-benchmark (`shaders/wgsl/fetch.wgsl`) has to show: it validates
//! with naga, has the two entry points and the override constants, and every order's constants
//! resolve. Its 12 variants against `cpu_sums` (bit for bit, one body for both GPU backends) are in
//! `tests/tests/fetch.rs` of the cross-backend test crate; the CPU twin's own tests (orders,
//! `cpu_sums`) in `terrain_core::reference::fetch`.

use render_wgpu::compute::validate_wgsl;
use render_wgpu::fetch::{order_axes, BUFFER_ENTRY, FETCH_WGSL, ORDERS, TEXTURE_ENTRY};

#[test]
fn fetch_wgsl_validates_with_naga() {
    let module = validate_wgsl("fetch.wgsl", FETCH_WGSL).unwrap_or_else(|e| panic!("{e}"));
    let entries: Vec<&str> = module
        .entry_points
        .iter()
        .map(|e| e.name.as_str())
        .collect();
    assert_eq!(entries, [BUFFER_ENTRY, TEXTURE_ENTRY]);
    let overrides: Vec<&str> = module
        .overrides
        .iter()
        .filter_map(|(_, o)| o.name.as_deref())
        .collect();
    assert_eq!(overrides, ["N", "OUTER", "MIDDLE", "INNER", "GROUP"]);
    // Every order's constants resolve (what wgpu does when it creates the pipelines).
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default(),
    )
    .validate(&module)
    .unwrap();
    for order in ORDERS {
        let [o, m, i] = order_axes(order).unwrap();
        let constants: naga::back::PipelineConstants = [
            ("N".to_string(), 32.0),
            ("OUTER".to_string(), o as f64),
            ("MIDDLE".to_string(), m as f64),
            ("INNER".to_string(), i as f64),
            ("GROUP".to_string(), 32.0),
        ]
        .into_iter()
        .collect();
        for entry in [BUFFER_ENTRY, TEXTURE_ENTRY] {
            naga::back::pipeline_constants::process_overrides(
                &module,
                &info,
                Some((naga::ShaderStage::Compute, entry)),
                &constants,
            )
            .unwrap_or_else(|e| panic!("{order} {entry}: {e}"));
        }
    }
}
