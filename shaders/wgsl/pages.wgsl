// GENERATED - DO NOT EDIT. Source: crates/terrain-core/src/layout.rs; regenerate with `cargo run -p isoterra -- gen-headers`.

// The 12 sample pages (MAX_SAMPLE_PAGES) of the render kernel.
@group(0) @binding(4) var<storage, read> page0: array<u32>;
@group(0) @binding(5) var<storage, read> page1: array<u32>;
@group(0) @binding(6) var<storage, read> page2: array<u32>;
@group(0) @binding(7) var<storage, read> page3: array<u32>;
@group(0) @binding(8) var<storage, read> page4: array<u32>;
@group(0) @binding(9) var<storage, read> page5: array<u32>;
@group(0) @binding(10) var<storage, read> page6: array<u32>;
@group(0) @binding(11) var<storage, read> page7: array<u32>;
@group(0) @binding(12) var<storage, read> page8: array<u32>;
@group(0) @binding(13) var<storage, read> page9: array<u32>;
@group(0) @binding(14) var<storage, read> page10: array<u32>;
@group(0) @binding(15) var<storage, read> page11: array<u32>;

// Word `i` of sample page `page` (a binding cannot be indexed dynamically).
fn page_word(page: u32, i: u32) -> u32 {
#if MULTI_PAGE
    switch page {
        case 0u: { return page0[i]; }
        case 1u: { return page1[i]; }
        case 2u: { return page2[i]; }
        case 3u: { return page3[i]; }
        case 4u: { return page4[i]; }
        case 5u: { return page5[i]; }
        case 6u: { return page6[i]; }
        case 7u: { return page7[i]; }
        case 8u: { return page8[i]; }
        case 9u: { return page9[i]; }
        case 10u: { return page10[i]; }
        default: { return page11[i]; }
    }
#else
    return page0[i];
#endif
}
