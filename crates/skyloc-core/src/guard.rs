//! Catching a panic of third-party code quietly.
//!
//! Some decoders (the `laz` crate's arithmetic decoder) panic on corrupt
//! input that no validation short of decoding can detect. skyloc catches
//! those panics and reports a clear error naming the file; [`catch_quiet`]
//! also keeps the panic's message and backtrace off stderr, which the
//! default hook would print even for a caught panic. Panics anywhere else
//! are bugs and still print through the hook that was installed before.

use std::cell::Cell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Once;

thread_local! {
    /// True on a thread while it runs inside [`catch_quiet`].
    static QUIET: Cell<bool> = const { Cell::new(false) };
}

static HOOK: Once = Once::new();

/// Installs, once per process, a panic hook that stays silent on threads
/// inside [`catch_quiet`] and otherwise calls the hook it replaced.
fn install_hook() {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(Cell::get) {
                previous(info);
            }
        }));
    });
}

/// Runs `f`, turning a panic into `Err` (its payload) without printing
/// anything. Nests: the quiet state of the thread is restored afterwards.
pub fn catch_quiet<T>(f: impl FnOnce() -> T) -> std::thread::Result<T> {
    install_hook();
    let before = QUIET.with(|q| q.replace(true));
    let out = catch_unwind(AssertUnwindSafe(f));
    QUIET.with(|q| q.set(before));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_caught_panic_is_an_error_and_the_quiet_state_is_restored() {
        assert_eq!(catch_quiet(|| 7).ok(), Some(7));
        let r: std::thread::Result<()> = catch_quiet(|| panic!("decoder table index"));
        assert!(r.is_err());
        assert!(!QUIET.with(Cell::get));
        let nested = catch_quiet(|| catch_quiet(|| panic!("inner")).is_err());
        assert_eq!(nested.ok(), Some(true));
        assert!(!QUIET.with(Cell::get));
    }
}
