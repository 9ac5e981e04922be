// Kernel specialisation: maps KernelConfig's -D defines to feature tests, method and precision.
//
// Twin of crates/terrain-core/src/config.rs (KernelConfig::defines). Contract: a block guarded by
// `#ifdef FEAT_X` is compiled only when the variant has feature X; inside it FEATURE_ON(f, FLAG_X)
// is a run-time test of FrameUniform.flags in GENERIC variants and the constant 1 in specialised
// ones (KernelConfig::accepts guarantees the frame's flags equal the compiled-in set). Method and
// precision are compile-time constants in specialised variants and read from the frame in GENERIC.
#ifndef PRECISION
#error "PRECISION is not defined: build with KernelConfig::defines()"
#endif

#ifdef GENERIC
#define FEATURE_ON(f, flag) ((((f)->flags) & (flag)) != 0u)
#define FRAME_METHOD(f) ((f)->method)
#define FRAME_NEUBAUER_ITERS(f) ((f)->neubauer_iters)
#define FRAME_PRECISION(f) ((f)->precision)
#else
#ifndef METHOD
#error "specialised variant without METHOD"
#endif
#ifndef NEUBAUER_ITERS
#error "specialised variant without NEUBAUER_ITERS"
#endif
#define FEATURE_ON(f, flag) 1
#define FRAME_METHOD(f) ((uint)(METHOD))
#define FRAME_NEUBAUER_ITERS(f) ((uint)(NEUBAUER_ITERS))
#define FRAME_PRECISION(f) ((uint)(PRECISION))
#endif
