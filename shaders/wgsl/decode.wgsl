// Decoding a chunk's packed sample words, for the compute modules that read them (occupancy.wgsl,
// pack.wgsl): a header without bindings, composed after the generated header shared.wgsl
// (PRECISION_*) and before the module, whose own `load_sample` reads the word. Twin of
// world::load_sample's arithmetic; the reference's f32 constants by bit pattern (1 / 65535, 1 / 255),
// so every decoded value is the CPU's.

const INV_65535_BITS: u32 = 0x37800080u;
const INV_255_BITS: u32 = 0x3b808081u;

fn f16_to_f32(h: u32) -> f32 {
    let sign = (h & 0x8000u) << 16u;
    let e = (h >> 10u) & 0x1Fu;
    let m = h & 0x3FFu;
    if (e == 0u) {
        let v = f32(m) * 5.9604645e-8f;
        return select(v, -v, sign != 0u);
    }
    return bitcast<f32>(sign | ((e + 112u) << 23u) | (m << 13u));
}

// The word (counted from the chunk's first) that holds sample `i` at precision `prec`.
fn sample_word(prec: u32, i: u32) -> u32 {
    switch prec {
        case PRECISION_F16, PRECISION_U16: {
            return i >> 1u;
        }
        case PRECISION_U8: {
            return i >> 2u;
        }
        default: {
            return i;
        }
    }
}

// Sample `i` at precision `prec`, from `word`, the word that holds it (`sample_word`).
fn decode_sample(prec: u32, word: u32, i: u32) -> f32 {
    switch prec {
        case PRECISION_F16: {
            return f16_to_f32((word >> ((i & 1u) * 16u)) & 0xFFFFu);
        }
        case PRECISION_U16: {
            let b = (word >> ((i & 1u) * 16u)) & 0xFFFFu;
            return f32(b) * bitcast<f32>(INV_65535_BITS);
        }
        case PRECISION_U8: {
            let b = (word >> ((i & 3u) * 8u)) & 0xFFu;
            return f32(b) * bitcast<f32>(INV_255_BITS);
        }
        default: {
            return bitcast<f32>(word);
        }
    }
}
