use ocl::{Buffer, Kernel};
use terrain_core::reference::intersect::*;
use glam::Vec3;
#[test]
fn exact_probe() {
    let b = render_ocl::OclBackend::new(&Default::default()).unwrap();
    let mut src = render_ocl::render_source();
    src += r#"
__kernel void probe(__global const float* in, __global float* out) {
    uint i = get_global_id(0);
    __global const float* p = in + i * 14;
    float c[8];
    for (int k = 0; k < 8; ++k) c[k] = p[k];
    float3 qa = (float3)(p[8], p[9], p[10]);
    float3 qb = (float3)(p[11], p[12], p[13]);
    float k[4];
    cubic_coefficients(c, qa, qb, k);
    k[0] -= 0.5f;
    float r1, r2;
    derivative_roots(k, &r1, &r2);
    float s = -1.0f;
    bool h = intersect_exact(c, qa, qb, 0.5f, &s);
    __global float* o = out + i * 8;
    o[0]=k[0];o[1]=k[1];o[2]=k[2];o[3]=k[3];o[4]=r1;o[5]=r2;o[6]=h?s:-1.0f; o[7] = eval_cubic(k, p[1]);
}
"#;
    let opts = b.build_options(&terrain_core::KernelConfig::Generic{precision: terrain_core::Precision::F32});
    let prog = b.build_program("probe", &src, &opts).unwrap();
    let n = 20000usize;
    let mut rng = 12345u64;
    let mut next = || { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; (rng >> 40) as f32 / (1u64 << 24) as f32 };
    let mut input = vec![0f32; n * 14];
    for v in input.iter_mut() { *v = next(); }
    let inb = Buffer::<f32>::builder().queue(b.queue().clone()).len(n*14).copy_host_slice(&input).build().unwrap();
    let outb = Buffer::<f32>::builder().queue(b.queue().clone()).len(n*8).build().unwrap();
    let k = Kernel::builder().program(&prog).name("probe").queue(b.queue().clone()).global_work_size(n).arg(&inb).arg(&outb).build().unwrap();
    unsafe { k.enq().unwrap(); }
    let mut out = vec![0f32; n*8];
    outb.read(&mut out).enq().unwrap();
    let mut bad = 0;
    for i in 0..n {
        let p = &input[i*14..];
        let c: [f32; 8] = p[..8].try_into().unwrap();
        let qa = Vec3::new(p[8],p[9],p[10]); let qb = Vec3::new(p[11],p[12],p[13]);
        let mut k = cubic_coefficients(&c, qa, qb); k[0] -= 0.5;
        let (r1, r2) = derivative_roots(&k);
        let s = intersect_exact(&c, qa, qb, 0.5).unwrap_or(-1.0);
        let want = [k[0],k[1],k[2],k[3],r1,r2,s,eval_cubic(&k, p[1])];
        let got = &out[i*8..i*8+8];
        if want.iter().zip(got).any(|(a,b)| a.to_bits()!=b.to_bits()) {
            bad += 1;
            if bad < 10 { for j in 0..8 { if want[j].to_bits()!=got[j].to_bits() { println!("case {i} field {j}: want {:e} got {:e}", want[j], got[j]); } } }
        }
    }
    println!("bad {bad} of {n}");
}
