//! A command's output folder written as one set ([`fluoreg_io::OutputSet`]): its files are
//! staged and moved in together at the end, so that a failure or a stop leaves the previous
//! run's files whole.

use std::path::Path;

use anyhow::{Context as _, Result};

/// Open the set for `dir` (made if missing): every file written under it from now on is
/// staged until [`finish`].
pub fn begin(dir: &Path, command: &str) -> Result<fluoreg_io::OutputSet> {
    let set = fluoreg_io::OutputSet::begin(dir, command)
        .with_context(|| format!("cannot write into the output folder {}", dir.display()))?;
    crate::signals::keep(unchanged(dir));
    Ok(set)
}

/// The same for a command that writes named files into a folder the user keeps other files
/// in (`case new`): staged and moved together, no manifest, nothing removed.
pub fn begin_unlisted(dir: &Path, command: &str) -> Result<fluoreg_io::OutputSet> {
    let set = fluoreg_io::OutputSet::begin_unlisted(dir, command)
        .with_context(|| format!("cannot write into the folder {}", dir.display()))?;
    crate::signals::keep(unchanged(dir));
    Ok(set)
}

fn unchanged(dir: &Path) -> String {
    format!(
        "nothing in {} was changed (this run's outputs were staged beside it and are removed; \
         the previous run's files are left whole)",
        dir.display()
    )
}

/// Move the set into place when the command's work succeeded; else drop it (the folder is left
/// as it was, and a note says so) and return the error.
pub fn finish<T>(set: fluoreg_io::OutputSet, work: Result<T>) -> Result<T> {
    let dir = set.dir().to_path_buf();
    let value = match work {
        Ok(value) => value,
        Err(e) => {
            drop(set);
            let cancelled = matches!(
                e.downcast_ref::<fluoreg::Error>(),
                Some(fluoreg::Error::Cancelled)
            );
            if !cancelled {
                tell!("note: {}", unchanged(&dir));
            }
            return Err(e);
        }
    };
    let done = set.commit()?;
    if !done.removed.is_empty() {
        tell!(
            "note: removed {} file(s) that the previous run wrote into {} and this one did not: {}",
            done.removed.len(),
            dir.display(),
            done.removed.join(", ")
        );
    }
    Ok(value)
}
