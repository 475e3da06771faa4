//! SIGINT and SIGTERM: the command stops at the library's next check (within one batch of
//! DRRs; [`fluoreg::Cancel`]), finishes or removes the file it is writing (every output is
//! written atomically), says what it kept and exits 130 (SIGINT) or 143 (SIGTERM), the
//! shell's codes for a process those signals ended. A second signal ends it at once.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// The signals seen, set by their handlers.
struct Seen {
    interrupt: Arc<AtomicBool>,
    terminate: Arc<AtomicBool>,
}

static SEEN: Mutex<Option<Seen>> = Mutex::new(None);

/// What the command has kept so far, for the message on a signal (the last note wins).
static KEPT: Mutex<Option<String>> = Mutex::new(None);

/// Handle SIGINT and SIGTERM from now on; the token that the command's work runs under.
pub fn install() -> fluoreg::Cancel {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let interrupt = Arc::new(AtomicBool::new(false));
    let terminate = Arc::new(AtomicBool::new(false));
    for (signal, flag, code) in [(SIGINT, &interrupt, 130), (SIGTERM, &terminate, 143)] {
        // The second signal of a kind exits at once (the handler sees its flag already set);
        // the first sets the flag. Registered in that order, as signal-hook documents.
        let registered =
            signal_hook::flag::register_conditional_shutdown(signal, code, flag.clone())
                .and_then(|_| signal_hook::flag::register(signal, flag.clone()));
        if let Err(e) = registered {
            tell!("warning: cannot handle signal {signal}: {e}; it will end the command at once");
        }
    }
    // A file-size limit (`ulimit -f`) would end the process with SIGXFSZ in mid-write; caught,
    // the write fails with EFBIG instead and the command reports it like a full disk.
    if let Err(e) = signal_hook::flag::register(
        signal_hook::consts::SIGXFSZ,
        Arc::new(AtomicBool::new(false)),
    ) {
        tell!("warning: cannot handle SIGXFSZ: {e}");
    }
    let (i, t) = (interrupt.clone(), terminate.clone());
    *SEEN.lock().unwrap_or_else(|p| p.into_inner()) = Some(Seen {
        interrupt,
        terminate,
    });
    fluoreg::Cancel::with_poll(move || i.load(Ordering::SeqCst) || t.load(Ordering::SeqCst))
}

/// The signal seen, as its name and the exit code it gives, if any.
pub fn received() -> Option<(&'static str, u8)> {
    let seen = SEEN.lock().unwrap_or_else(|p| p.into_inner());
    let seen = seen.as_ref()?;
    if seen.terminate.load(Ordering::SeqCst) {
        Some(("SIGTERM", 143))
    } else if seen.interrupt.load(Ordering::SeqCst) {
        Some(("SIGINT", 130))
    } else {
        None
    }
}

/// An error when a signal has been seen: for the command's own loops between the library's
/// checks (before each write, each frame, each run).
pub fn check() -> anyhow::Result<()> {
    match received() {
        Some(_) => Err(fluoreg::Error::Cancelled.into()),
        None => Ok(()),
    }
}

/// Note what the command has kept so far (said if a signal stops it).
pub fn keep(note: impl Into<String>) {
    *KEPT.lock().unwrap_or_else(|p| p.into_inner()) = Some(note.into());
}

/// What the command kept, in words.
pub fn kept() -> String {
    KEPT.lock()
        .unwrap_or_else(|p| p.into_inner())
        .clone()
        .unwrap_or_else(|| "nothing was written".into())
}
