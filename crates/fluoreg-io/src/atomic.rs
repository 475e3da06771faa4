//! Atomic file replacement: write a sibling temporary file, sync it, rename it into place.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::IoError;

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A temporary name beside `path`, unique within this process and across processes.
fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.tmp-{}-{n}", std::process::id()))
}

/// Remove the temporary files of earlier writes to `path` whose process is gone (a process
/// killed while writing leaves its temporary file; a later write to the same target sweeps
/// it). A temporary name holds its writer's process id; a file of a live process (this one
/// included: another thread may be writing) is left alone. Where `/proc` does not tell
/// whether a process lives (not Linux), nothing is removed.
fn sweep_stale_temporaries(path: &Path) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return;
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    remove_left_by_dead_processes(dir, &format!(".{}.tmp-", name.to_string_lossy()));
}

/// Remove the entries of `dir` (files or folders) named `PREFIX` + `PID-...` whose process
/// `PID` is gone; those of live processes (this one included) are left. Nothing is removed
/// where `/proc` does not tell whether a process lives (not Linux).
pub(crate) fn remove_left_by_dead_processes(dir: &Path, prefix: &str) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let file_name = file_name.to_string_lossy();
        let Some(rest) = file_name.strip_prefix(prefix) else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid != std::process::id() && process_alive(pid) == Some(false) {
            let path = entry.path();
            let _ = match entry.file_type() {
                Ok(t) if t.is_dir() => std::fs::remove_dir_all(&path),
                _ => std::fs::remove_file(&path),
            };
        }
    }
}

/// Whether the process `pid` still runs, where `/proc` tells (Linux): a zombie (killed, not
/// yet reaped by its parent) does not. `None` without `/proc`.
pub(crate) fn process_alive(pid: u32) -> Option<bool> {
    if !Path::new("/proc/self").exists() {
        return None;
    }
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return Some(false);
    };
    // The state follows the command name, which is in parentheses and may hold spaces.
    let state = stat
        .rsplit_once(')')
        .and_then(|(_, rest)| rest.trim_start().chars().next());
    Some(!matches!(state, Some('Z' | 'X')))
}

/// Write `path` through `fill`, atomically: readers see the old file or the whole new one,
/// never a part. On any failure the temporary file is removed and `path` is left untouched;
/// temporary files that killed processes left beside `path` are removed afterwards. Under the
/// folder of an open [`OutputSet`](crate::OutputSet) the file is written into the set's
/// staging folder instead, and moved into place with the rest of the set.
pub fn atomic_write(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), IoError> {
    let target = crate::output_set::staged(path)?.unwrap_or_else(|| path.to_path_buf());
    let tmp = temp_path(&target);
    let result = (|| {
        let file = File::create(&tmp)?;
        let mut w = BufWriter::new(file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, &target)
    })();
    let result = result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        IoError::io(path, e)
    });
    sweep_stale_temporaries(path);
    result
}

/// Whether `a` and `b` name the same file: the same device and inode when both exist (a hard
/// link, a symbolic link or `dir/../x` are the same file), else the same
/// [`resolved_path`] (an output that does not exist yet). For refusing an output that would replace
/// one of the command's inputs, before anything is read.
pub fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt as _;
        if let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return (ma.dev(), ma.ino()) == (mb.dev(), mb.ino());
        }
    }
    resolved_path(a) == resolved_path(b)
}

/// `path` with links resolved as far as it exists: its deepest existing ancestor made
/// canonical, the rest (not yet created) appended. Two paths that resolve alike name one
/// place, whether or not it exists yet.
pub fn resolved_path(path: &Path) -> PathBuf {
    // `Path::parent` of a bare file name is the empty path: the current folder.
    let path = if path.as_os_str().is_empty() {
        Path::new(".")
    } else {
        path
    };
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    for ancestor in absolute.ancestors() {
        if let Ok(canonical) = ancestor.canonicalize() {
            let rest = absolute.strip_prefix(ancestor).unwrap_or(Path::new(""));
            return canonical.join(rest);
        }
    }
    absolute
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn a_path_resolves_through_its_existing_part_and_keeps_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().canonicalize().unwrap();
        std::fs::create_dir(real.join("a")).unwrap();
        let via_dots = dir.path().join("a/../a/new/file.png");
        assert_eq!(resolved_path(&via_dots), real.join("a/new/file.png"));
        let here = std::env::current_dir().unwrap().canonicalize().unwrap();
        assert_eq!(resolved_path(Path::new("")), here);
    }

    #[test]
    fn a_failed_write_leaves_neither_a_partial_file_nor_a_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.bin");
        std::fs::write(&path, b"old").unwrap();
        let e = atomic_write(&path, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("out.bin") && e.to_string().contains("disk full"));
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        atomic_write(&path, |w| w.write_all(b"new")).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_killed_writers_temporary_is_swept_by_the_next_write() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.tif");
        // A process id above the kernel's maximum (2^22) cannot be alive.
        let stale = dir.path().join(".big.tif.tmp-4194305-0");
        let live = dir
            .path()
            .join(format!(".big.tif.tmp-{}-99", std::process::id()));
        let other = dir.path().join(".other.tif.tmp-4194305-0");
        for p in [&stale, &live, &other] {
            std::fs::write(p, b"half").unwrap();
        }
        atomic_write(&path, |w| w.write_all(b"new")).unwrap();
        assert!(!stale.exists(), "the dead writer's temporary is gone");
        assert!(live.exists(), "a live process's temporary stays");
        assert!(other.exists(), "another target's temporary stays");
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
    }
}
