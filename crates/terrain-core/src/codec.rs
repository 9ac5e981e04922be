//! The sample codec: how a density is stored at each precision in u32 words, exactly as the kernels
//! read it. f16/u16 put sample `2k` in the low half of word `k`, u8 puts sample `4k + j` in byte
//! `j`; f32 is the word itself. Used by the world model, occupancy and sparse packing alike.

use crate::config::Precision;

/// Encodes one density into its stored representation (the low bits of a word).
pub fn encode(p: Precision, v: f32) -> u32 {
    match p {
        Precision::F32 => v.to_bits(),
        Precision::F16 => half::f16::from_f32(v).to_bits() as u32,
        Precision::U16 => (v.clamp(0.0, 1.0) * 65535.0 + 0.5) as u32,
        Precision::U8 => (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u32,
    }
}

/// Decodes a stored value (the kernels' `decode_sample` does the same operations).
pub fn decode(p: Precision, bits: u32) -> f32 {
    match p {
        Precision::F32 => f32::from_bits(bits),
        Precision::F16 => half::f16::from_bits(bits as u16).to_f32(),
        // Multiplication by the rounded reciprocal, not division: both GPU languages round a
        // multiplication exactly, but neither promises a correctly rounded division.
        Precision::U16 => bits as f32 * (1.0 / 65535.0),
        Precision::U8 => bits as f32 * (1.0 / 255.0),
    }
}

/// Quantises `v` to what the precision can store.
pub fn quantize(p: Precision, v: f32) -> f32 {
    decode(p, encode(p, v))
}

/// Words needed for `count` samples.
pub fn words_for(p: Precision, count: usize) -> usize {
    count.div_ceil(p.per_word())
}

/// Reads sample `i` from packed words.
#[inline]
pub fn load_sample(p: Precision, words: &[u32], i: usize) -> f32 {
    match p {
        Precision::F32 => f32::from_bits(words[i]),
        Precision::F16 | Precision::U16 => decode(p, (words[i >> 1] >> ((i & 1) * 16)) & 0xFFFF),
        Precision::U8 => decode(p, (words[i >> 2] >> ((i & 3) * 8)) & 0xFF),
    }
}

/// Writes sample `i` into packed words.
#[inline]
pub fn store_sample(p: Precision, words: &mut [u32], i: usize, v: f32) {
    let e = encode(p, v);
    match p {
        Precision::F32 => words[i] = e,
        Precision::F16 | Precision::U16 => {
            let sh = (i & 1) * 16;
            words[i >> 1] = (words[i >> 1] & !(0xFFFF << sh)) | (e << sh);
        }
        Precision::U8 => {
            let sh = (i & 3) * 8;
            words[i >> 2] = (words[i >> 2] & !(0xFF << sh)) | (e << sh);
        }
    }
}
