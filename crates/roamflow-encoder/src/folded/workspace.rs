//! The activation buffers a forward pass reuses.

/// Reused activation buffers (allocating them per call costs page faults on every layer).
#[derive(Default)]
pub(super) struct Workspace {
    pub(super) cur: Vec<f32>,
    pub(super) next: Vec<f32>,
    pub(super) expanded: Vec<f32>,
    pub(super) depthwise: Vec<f32>,
    pub(super) sums: Vec<f32>,
    pub(super) partial: Vec<f32>,
    pub(super) norm: Vec<f32>,
    pub(super) hidden: Vec<f32>,
    pub(super) gate: Vec<f32>,
}

/// `buf[..n]`, growing `buf` when it is shorter.
pub(super) fn slot(buf: &mut Vec<f32>, n: usize) -> &mut [f32] {
    if buf.len() < n {
        buf.resize(n, 0.0);
    }
    &mut buf[..n]
}
