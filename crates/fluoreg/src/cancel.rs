//! Stopping long work from outside: a [`Cancel`] token, checked by every long loop of the
//! library (each batch of DRRs of a registration, its levels, the global search's stages and
//! candidates, each tracked frame, each simulated view).
//!
//! The token a loop checks is the one its thread runs under ([`Cancel::run`]); without one,
//! nothing is ever cancelled. A cancelled registration renders no further DRR (every pose it
//! asks for costs the measure's worst value, which ends each optimiser's level within its
//! iteration limit at the cost of arithmetic only) and returns [`Error::Cancelled`] at its
//! next check; what it returns is never a result.

use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::error::{Error, Result};

/// What a token asks besides its own flag: `true` cancels (a Python binding's signal check).
type Poll = Arc<dyn Fn() -> bool + Send + Sync>;

/// A cancellation token: cloned freely (the clones share one flag), cancelled once by anyone
/// (a signal handler, a timer, a progress callback), seen by the work running under it.
#[derive(Clone, Default)]
pub struct Cancel {
    flag: Arc<AtomicBool>,
    poll: Option<Poll>,
}

impl std::fmt::Debug for Cancel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cancel")
            .field("cancelled", &self.flag.load(Ordering::Relaxed))
            .finish_non_exhaustive()
    }
}

thread_local! {
    static CURRENT: RefCell<Option<Cancel>> = const { RefCell::new(None) };
}

impl Cancel {
    /// A token not cancelled.
    pub fn new() -> Self {
        Self::default()
    }

    /// A token that also asks `poll` at each check and cancels itself when it says `true`
    /// (for a caller whose own interrupt is seen only by asking, as Python's is). `poll` runs
    /// on the thread that checks.
    pub fn with_poll(poll: impl Fn() -> bool + Send + Sync + 'static) -> Self {
        Self {
            flag: Arc::default(),
            poll: Some(Arc::new(poll)),
        }
    }

    /// Cancel the work running under this token (and every clone of it).
    pub fn cancel(&self) {
        self.flag.store(true, Ordering::SeqCst);
    }

    /// Whether the token is cancelled (its poll asked first, if it has one).
    pub fn is_cancelled(&self) -> bool {
        if !self.flag.load(Ordering::SeqCst) && self.poll.as_ref().is_some_and(|p| p()) {
            self.cancel();
        }
        self.flag.load(Ordering::SeqCst)
    }

    /// Run `work` on this thread under this token (the previous one restored after), so that
    /// the library's loops within it check it.
    pub fn run<T>(&self, work: impl FnOnce() -> T) -> T {
        let previous = CURRENT.with(|c| c.replace(Some(self.clone())));
        struct Restore(Option<Cancel>);
        impl Drop for Restore {
            fn drop(&mut self) {
                let previous = self.0.take();
                CURRENT.with(|c| *c.borrow_mut() = previous);
            }
        }
        let _restore = Restore(previous);
        work()
    }

    /// The token this thread runs under, if any (to hand to work on other threads).
    pub fn current() -> Option<Cancel> {
        CURRENT.with(|c| c.borrow().clone())
    }
}

/// Whether the token this thread runs under is cancelled.
pub(crate) fn cancelled() -> bool {
    CURRENT.with(|c| c.borrow().as_ref().is_some_and(Cancel::is_cancelled))
}

/// [`Error::Cancelled`] when the token this thread runs under is cancelled.
pub fn check() -> Result<()> {
    if cancelled() {
        Err(Error::Cancelled)
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_is_seen_only_by_the_work_running_under_it() {
        assert!(check().is_ok(), "no token: never cancelled");
        let token = Cancel::new();
        let clone = token.clone();
        token.run(|| {
            assert!(check().is_ok());
            clone.cancel();
            assert_eq!(check(), Err(Error::Cancelled));
            // A nested token replaces it for its work, then it is back.
            Cancel::new().run(|| assert!(check().is_ok()));
            assert_eq!(check(), Err(Error::Cancelled));
        });
        assert!(check().is_ok(), "the token ends with its work");
        // Another thread does not inherit it.
        token.run(|| std::thread::spawn(|| check().is_ok()).join().unwrap());
        assert!(token.run(|| std::thread::spawn(|| check().is_ok()).join().unwrap()));
    }

    #[test]
    fn a_polled_token_cancels_itself_when_its_poll_says_so() {
        let asked = Arc::new(AtomicBool::new(false));
        let a = asked.clone();
        let token = Cancel::with_poll(move || a.load(Ordering::SeqCst));
        assert!(!token.is_cancelled());
        asked.store(true, Ordering::SeqCst);
        assert!(token.is_cancelled());
        asked.store(false, Ordering::SeqCst);
        assert!(token.is_cancelled(), "once cancelled, it stays cancelled");
    }
}
