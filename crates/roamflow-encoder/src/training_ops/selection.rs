//! Whether the training ops run: on Flex with autodiff ([`applies`]), unless the calling
//! thread is inside [`with_burn_ops`], the switch to burn's own ops (the reference path).

use burn::tensor::Device;

thread_local! {
    static BURN_OPS_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with burn's own ops in place of these on the calling thread: the reference
/// path, for tests and for checking a suspected kernel bug. The setting is the calling
/// thread's: work `f` hands to another thread (a `rayon::ThreadPool::install`) does not
/// see it. It is restored when `f` returns or panics.
pub fn with_burn_ops<R>(f: impl FnOnce() -> R) -> R {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            BURN_OPS_ONLY.with(|b| b.set(self.0));
        }
    }
    let _restore = Restore(BURN_OPS_ONLY.with(|b| b.replace(true)));
    f()
}

/// Whether the calling thread is inside [`with_burn_ops`] (to hand the setting on to
/// threads it starts).
pub fn burn_ops_only() -> bool {
    BURN_OPS_ONLY.with(|b| b.get())
}

/// Whether the custom training ops are used for tensors on `device`: Flex with autodiff,
/// outside [`with_burn_ops`]. (The callers also check that values are `f32`.)
pub(crate) fn applies(device: &Device) -> bool {
    !BURN_OPS_ONLY.with(|b| b.get())
        && device.is_autodiff()
        && device.clone().without_autodiff() == Device::flex()
}
