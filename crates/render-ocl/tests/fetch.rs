//! What only the OpenCL storage micro-benchmark (`shaders/cl/fetch.cl`) has to show: contraction
//! off, the image sampler, and one kernel pair per order. Its 12 variants against `cpu_sums` (bit
//! for bit, one body for both GPU backends) are in `tests/tests/fetch.rs` of the cross-backend test
//! crate; the CPU twin's own tests (orders, `cpu_sums`) in `terrain_core::reference::fetch`.

use render_ocl::fetch::{order_axes, FETCH_CL, ORDERS};

#[test]
fn source_has_a_kernel_pair_per_order() {
    assert!(FETCH_CL.contains("#pragma OPENCL FP_CONTRACT OFF"));
    assert!(FETCH_CL
        .contains("CLK_NORMALIZED_COORDS_FALSE | CLK_ADDRESS_CLAMP_TO_EDGE | CLK_FILTER_NEAREST"));
    for order in ORDERS {
        let [o, m, i] = order_axes(order).unwrap();
        let line = format!("FETCH_ORDER({order}, {o}, {m}, {i})");
        assert!(FETCH_CL.contains(&line), "fetch.cl lacks `{line}`");
    }
}
