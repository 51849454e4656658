//! CPU kernels of the folded inference path ([`crate::folded`]), on channels-last (`[H, W, C]`)
//! activations.
//!
//! Each kernel is written once as plain loops that LLVM vectorises, and compiled twice by
//! [`simd_kernel!`]: for the baseline target and, on x86-64, with AVX2 + FMA enabled,
//! picked at run time. The baseline build keeps `a * b + c` (an `f32::mul_add` there would
//! be a library call per value); the AVX2 build fuses it. The 1x1 convolutions are GEMMs
//! from the `gemm` crate, which does its own run-time dispatch.

#[macro_use]
mod simd; // before the modules that use `simd_kernel!`
#[cfg(target_arch = "x86_64")]
mod avx2;
mod columns;
mod depthwise_conv;
mod matmul;
mod row_chunks;
mod se_gate;
#[cfg(test)]
mod testing;
mod window;

pub(crate) use columns::{
    add_centered_squares, add_column_sums, bias_add, bias_silu, scale_columns,
};
pub(crate) use depthwise_conv::depthwise;
pub(crate) use matmul::{matmul_strided, matmul_then};
pub(crate) use row_chunks::for_row_chunks;
pub(crate) use se_gate::se_gate;
pub(crate) use simd::{madd, sigmoid, silu};
pub(crate) use window::{Window, im2col_nchw};
