//! The outputs of one command as a set: written into a staging folder beside the output folder
//! and moved into it together, with a manifest of what the run wrote, so that the folder holds
//! the previous run's files or this run's, never a mix.
//!
//! While an [`OutputSet`] for a folder is open, every [`atomic_write`](crate::atomic_write)
//! (and so every writer of this crate) of a file under that folder writes into the staging
//! folder instead; [`OutputSet::staged_path`] gives the staged name for a file a command
//! streams itself. [`OutputSet::commit`] then, holding a lock on the folder:
//!
//! 0. checks that no folder stands where a file of the set goes, and no file where one of its
//!    folders goes (the rename would fail part-way; refused with the folder unchanged);
//! 1. writes the manifest `fluoreg-outputs-COMMAND.json` (each file's name and bytes) into the
//!    staging folder;
//! 2. removes the previous manifest of the same command from the folder (from here until step
//!    5 the folder is not a complete set, and says so by having no manifest);
//! 3. renames each staged file into place (a rename within one file system: it needs no space
//!    and is atomic per file);
//! 4. removes the files the previous manifest of this command lists that this run did not
//!    write (pictures of another `--pictures` choice, views of another name), unless another
//!    command's manifest in the folder lists them;
//! 5. renames the new manifest into place and removes the staging folder.
//!
//! A failure while writing (a full disk, a refused file, a stopped run) leaves the folder as it
//! was: dropping an uncommitted set removes its staging folder. A failure while moving (step
//! 3) names the files already replaced and those still staged. The staging folder of a killed
//! process is removed by the next set opened on the same folder.
//!
//! Files in the folder that no manifest lists (the user's own, a case file beside the outputs)
//! are never touched.

use std::collections::BTreeSet;
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use crate::IoError;

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// The open sets of this process: (the folder made canonical, its staging folder, the
/// relative names staged so far).
static OPEN: Mutex<Vec<(PathBuf, PathBuf, BTreeSet<PathBuf>)>> = Mutex::new(Vec::new());

/// The manifest's file name for `command`.
pub fn manifest_name(command: &str) -> String {
    format!("fluoreg-outputs-{command}.json")
}

/// Whether `name` is the manifest of some command.
fn is_manifest(name: &str) -> bool {
    name.starts_with("fluoreg-outputs-") && name.ends_with(".json")
}

/// One file of a set, as the manifest lists it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ManifestFile {
    /// The path inside the output folder, with `/` between its parts.
    pub name: String,
    /// Its size in bytes.
    pub bytes: u64,
}

/// The manifest of a set: what one run of a command wrote into its output folder.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OutputsManifest {
    /// The fluoreg version that wrote it.
    pub fluoreg_version: String,
    /// The command (`register`, `simulate`, ...).
    pub command: String,
    /// When the set was moved into place, seconds since 1970-01-01 UTC.
    pub written_unix_s: u64,
    /// The files, sorted by name (the manifest itself not included).
    pub files: Vec<ManifestFile>,
}

/// What a commit did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Committed {
    /// The files moved into the folder.
    pub files: usize,
    /// How many of them replaced a file of the same name.
    pub replaced: usize,
    /// Files of the previous run of this command that this run did not write, removed.
    pub removed: Vec<String>,
}

/// The outputs of one command, staged and then moved into their folder together (see the
/// module's documentation).
#[derive(Debug)]
pub struct OutputSet {
    dir: PathBuf,
    canonical: PathBuf,
    staging: PathBuf,
    command: String,
    listed: bool,
    /// Whether `begin` made the folder (an uncommitted set then removes it again, if empty).
    created: bool,
    open: bool,
}

/// `name` as manifest text: its parts joined by `/`.
fn manifest_text(relative: &Path) -> String {
    relative
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

/// A manifest's name back as a relative path, refused when it could leave the folder.
fn relative_from_manifest(name: &str) -> Option<PathBuf> {
    let path = PathBuf::from(name);
    path.components()
        .all(|c| matches!(c, Component::Normal(_)))
        .then_some(path)
}

/// Remove staging folders of `canonical` left by processes that are gone (killed while
/// writing): beside it and inside it.
fn sweep_stale_staging(canonical: &Path) {
    if let (Some(parent), Some(name)) = (canonical.parent(), canonical.file_name()) {
        let beside = format!(".{}.staging-", name.to_string_lossy());
        crate::atomic::remove_left_by_dead_processes(parent, &beside);
    }
    crate::atomic::remove_left_by_dead_processes(canonical, ".fluoreg-staging-");
}

#[cfg(unix)]
fn device(path: &Path) -> Option<u64> {
    use std::os::unix::fs::MetadataExt as _;
    std::fs::metadata(path).ok().map(|m| m.dev())
}

#[cfg(not(unix))]
fn device(_: &Path) -> Option<u64> {
    Some(0)
}

/// Make a staging folder for `canonical`: beside it when its parent takes one on the same file
/// system (so that renames move the files), else inside it (a mount point, a read-only
/// parent).
fn make_staging(canonical: &Path) -> Result<PathBuf, IoError> {
    let tag = format!(
        "staging-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    );
    if let (Some(parent), Some(name)) = (canonical.parent(), canonical.file_name()) {
        let beside = parent.join(format!(".{}.{tag}", name.to_string_lossy()));
        if std::fs::create_dir(&beside).is_ok() {
            if device(&beside) == device(canonical) {
                return Ok(beside);
            }
            let _ = std::fs::remove_dir(&beside);
        }
    }
    let inside = canonical.join(format!(".fluoreg-{tag}"));
    std::fs::create_dir(&inside).map_err(|e| IoError::io(&inside, e))?;
    Ok(inside)
}

impl OutputSet {
    /// Open a set for the folder `dir` (made if missing) and the command `command` (a word,
    /// part of the manifest's name).
    pub fn begin(dir: &Path, command: &str) -> Result<Self, IoError> {
        Self::open(dir, command, true)
    }

    /// A set without a manifest: staged and moved together, but nothing of an earlier run is
    /// removed. For a command that writes named files into a folder the user keeps other files
    /// in (a case file and its masks beside the X-rays).
    pub fn begin_unlisted(dir: &Path, command: &str) -> Result<Self, IoError> {
        Self::open(dir, command, false)
    }

    fn open(dir: &Path, command: &str, listed: bool) -> Result<Self, IoError> {
        let created = !dir.exists();
        if !created && !dir.is_dir() {
            return Err(IoError::Outputs {
                path: dir.to_path_buf(),
                message: "expected a folder for the outputs, found a file".into(),
            });
        }
        std::fs::create_dir_all(dir).map_err(|e| IoError::io(dir, e))?;
        let canonical = dir.canonicalize().map_err(|e| IoError::io(dir, e))?;
        sweep_stale_staging(&canonical);
        let mut open = OPEN.lock().unwrap_or_else(|p| p.into_inner());
        if open.iter().any(|(d, _, _)| *d == canonical) {
            return Err(IoError::Outputs {
                path: dir.to_path_buf(),
                message: "a set of outputs is already being written into this folder".into(),
            });
        }
        let staging = make_staging(&canonical)?;
        open.push((canonical.clone(), staging.clone(), BTreeSet::new()));
        Ok(Self {
            dir: dir.to_path_buf(),
            canonical,
            staging,
            command: command.to_string(),
            listed,
            created,
            open: true,
        })
    }

    /// The output folder, as given.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Where a file that the command writes itself (a log it streams) is staged: `path` is its
    /// place in the output folder. Recorded as part of the set.
    pub fn staged_path(&self, path: &Path) -> Result<PathBuf, IoError> {
        staged(path)?.ok_or_else(|| IoError::Outputs {
            path: path.to_path_buf(),
            message: format!("not inside the output folder {}", self.dir.display()),
        })
    }

    /// Move the staged files into the folder (see the module's documentation).
    pub fn commit(mut self) -> Result<Committed, IoError> {
        let files = self.forget();
        let lock = std::fs::File::open(&self.canonical).map_err(|e| IoError::io(&self.dir, e));
        // Two processes committing into one folder take turns; each set lands whole.
        let locked = lock.and_then(|f| {
            f.lock().map_err(|e| IoError::io(&self.dir, e))?;
            Ok(f)
        });
        let prepared = locked.and_then(|lock| {
            self.check_targets(&files)?;
            Ok((lock, self.write_manifest(&files)?))
        });
        let (_lock, staged_manifest) = match prepared {
            Ok(p) => p,
            Err(e) => {
                // Nothing moved yet: the folder is as it was.
                let _ = std::fs::remove_dir_all(&self.staging);
                return Err(e);
            }
        };
        self.move_into_place(&files, staged_manifest.as_deref())
    }

    /// Refuse, before anything is moved, a set whose file would land on a folder of that name
    /// or under a file that stands where its folder should be: a rename would fail there
    /// part-way through the set.
    fn check_targets(&self, files: &[PathBuf]) -> Result<(), IoError> {
        for relative in files {
            let mut at = self.canonical.clone();
            let parts: Vec<_> = relative.components().collect();
            for (k, part) in parts.iter().enumerate() {
                at.push(part);
                let Ok(meta) = std::fs::symlink_metadata(&at) else {
                    break;
                };
                let last = k + 1 == parts.len();
                let problem = match (last, meta.is_dir()) {
                    (true, true) => "a folder stands where this run writes a file",
                    (false, false) => "a file stands where this run needs a folder",
                    _ => continue,
                };
                return Err(IoError::Outputs {
                    path: at,
                    message: format!(
                        "{problem}; nothing in {} was changed (move it away or choose \
                         another output folder)",
                        self.dir.display()
                    ),
                });
            }
        }
        Ok(())
    }

    /// The manifest of `files`, written into the staging folder (none for an unlisted set).
    fn write_manifest(&self, files: &[PathBuf]) -> Result<Option<PathBuf>, IoError> {
        if !self.listed {
            return Ok(None);
        }
        let mut listed = Vec::new();
        for relative in files {
            let bytes = std::fs::metadata(self.staging.join(relative))
                .map_err(|e| IoError::io(&self.dir.join(relative), e))?
                .len();
            listed.push(ManifestFile {
                name: manifest_text(relative),
                bytes,
            });
        }
        let manifest = OutputsManifest {
            fluoreg_version: env!("CARGO_PKG_VERSION").to_string(),
            command: self.command.clone(),
            written_unix_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
            files: listed,
        };
        let staged_manifest = self.staging.join(manifest_name(&self.command));
        crate::write_json(&staged_manifest, &manifest)?;
        Ok(Some(staged_manifest))
    }

    /// Steps 2 to 5 of a commit.
    fn move_into_place(
        &self,
        files: &[PathBuf],
        staged_manifest: Option<&Path>,
    ) -> Result<Committed, IoError> {
        let manifest_name = manifest_name(&self.command);
        let (previous, kept_by_others) = match staged_manifest {
            Some(_) => {
                let previous = read_manifest(&self.canonical.join(&manifest_name));
                remove_if_present(&self.canonical.join(&manifest_name))
                    .map_err(|e| IoError::io(&self.dir.join(&manifest_name), e))?;
                let others = files_of_other_manifests(&self.canonical, &manifest_name);
                (previous, others)
            }
            None => (None, BTreeSet::new()),
        };
        let mut replaced = 0;
        for (k, relative) in files.iter().enumerate() {
            let target = self.canonical.join(relative);
            let moved = (|| {
                if let Some(parent) = target.parent() {
                    std::fs::create_dir_all(parent)?;
                }
                let existed = target.exists();
                std::fs::rename(self.staging.join(relative), &target)?;
                Ok::<_, std::io::Error>(existed)
            })();
            match moved {
                Ok(existed) => replaced += usize::from(existed),
                Err(e) => return Err(self.partly_moved(files, k, &e)),
            }
        }
        let new: BTreeSet<String> = files.iter().map(|p| manifest_text(p)).collect();
        let mut removed = Vec::new();
        for old in previous.iter().flat_map(|m| &m.files) {
            let Some(relative) = relative_from_manifest(&old.name) else {
                continue;
            };
            if new.contains(&old.name) || kept_by_others.contains(&old.name) {
                continue;
            }
            let path = self.canonical.join(&relative);
            if path.is_file() && std::fs::remove_file(&path).is_ok() {
                removed.push(old.name.clone());
                // Folders the old set made and left empty go too (remove_dir refuses others).
                for parent in relative.ancestors().skip(1) {
                    if parent.as_os_str().is_empty()
                        || std::fs::remove_dir(self.canonical.join(parent)).is_err()
                    {
                        break;
                    }
                }
            }
        }
        if let Some(staged) = staged_manifest {
            std::fs::rename(staged, self.canonical.join(&manifest_name))
                .map_err(|e| IoError::io(&self.dir.join(&manifest_name), e))?;
        }
        let _ = std::fs::remove_dir_all(&self.staging);
        Ok(Committed {
            files: files.len(),
            replaced,
            removed,
        })
    }

    /// The error of a move that failed at file `k`: what was replaced, what is still staged.
    fn partly_moved(&self, files: &[PathBuf], k: usize, e: &std::io::Error) -> IoError {
        let names = |range: &[PathBuf]| {
            if range.is_empty() {
                "none".to_string()
            } else {
                range
                    .iter()
                    .map(|p| manifest_text(p))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        };
        IoError::Outputs {
            path: self.dir.clone(),
            message: format!(
                "moving this run's outputs into place failed at {} ({}): moved in: {}; not \
                 moved: {} (they are in {}); the folder is not a complete set of this {} run: \
                 run the command again",
                manifest_text(&files[k]),
                crate::describe_io(e),
                names(&files[..k]),
                names(&files[k..]),
                self.staging.display(),
                self.command
            ),
        }
    }

    /// Close the set in this process's registry; the names staged.
    fn forget(&mut self) -> Vec<PathBuf> {
        self.open = false;
        let mut open = OPEN.lock().unwrap_or_else(|p| p.into_inner());
        let at = open.iter().position(|(d, _, _)| *d == self.canonical);
        at.map(|k| open.remove(k).2.into_iter().collect())
            .unwrap_or_default()
    }
}

impl Drop for OutputSet {
    /// An uncommitted set (an error, a stopped run): its staged files are removed, the folder
    /// is left as it was.
    fn drop(&mut self) {
        if self.open {
            self.forget();
            let _ = std::fs::remove_dir_all(&self.staging);
            if self.created {
                let _ = std::fs::remove_dir(&self.canonical);
            }
        }
    }
}

fn remove_if_present(path: &Path) -> std::io::Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

/// A manifest, if the file exists and reads as one (a damaged manifest lists nothing).
fn read_manifest(path: &Path) -> Option<OutputsManifest> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// The files that the manifests of other commands in `dir` list.
fn files_of_other_manifests(dir: &Path, own: &str) -> BTreeSet<String> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return BTreeSet::new();
    };
    entries
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| is_manifest(n) && n != own)
        .filter_map(|n| read_manifest(&dir.join(n)))
        .flat_map(|m| m.files.into_iter().map(|f| f.name))
        .collect()
}

/// Where a write of `path` goes: the staged path when `path` lies under the folder of an open
/// set (its folders made in the staging folder; the name recorded), else `None`.
pub(crate) fn staged(path: &Path) -> Result<Option<PathBuf>, IoError> {
    let mut open = OPEN.lock().unwrap_or_else(|p| p.into_inner());
    if open.is_empty() {
        return Ok(None);
    }
    let (Some(parent), Some(name)) = (path.parent(), path.file_name()) else {
        return Ok(None);
    };
    // The parent may not exist yet (a subfolder of the set).
    let resolved = crate::resolved_path(parent);
    for (dir, staging, files) in open.iter_mut() {
        let Ok(inside) = resolved.strip_prefix(&*dir) else {
            continue;
        };
        let relative = inside.join(name);
        let target = staging.join(&relative);
        if let Some(folder) = target.parent() {
            std::fs::create_dir_all(folder).map_err(|e| IoError::io(path, e))?;
        }
        files.insert(relative);
        return Ok(Some(target));
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write(path: &Path, text: &str) -> Result<(), IoError> {
        crate::atomic_write(path, |w| w.write_all(text.as_bytes()))
    }

    fn listing(dir: &Path) -> Vec<(String, String)> {
        let mut out: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .filter(|e| e.path().is_file())
            .map(|e| {
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read_to_string(e.path()).unwrap(),
                )
            })
            .collect();
        out.sort();
        out
    }

    #[test]
    fn a_set_lands_whole_and_replaces_the_previous_runs_files() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        let set = OutputSet::begin(&out, "register").unwrap();
        write(&out.join("a.png"), "a1").unwrap();
        write(&out.join("b.png"), "b1").unwrap();
        // Nothing is visible before the commit.
        assert!(listing(&out).is_empty());
        let done = set.commit().unwrap();
        assert_eq!((done.files, done.replaced), (2, 0));
        std::fs::write(out.join("mine.txt"), "user").unwrap();

        let set = OutputSet::begin(&out, "register").unwrap();
        write(&out.join("a.png"), "a2").unwrap();
        write(&out.join("sub/c.png"), "c2").unwrap();
        let done = set.commit().unwrap();
        assert_eq!((done.files, done.replaced), (2, 1));
        assert_eq!(done.removed, vec!["b.png".to_string()]);
        let names: Vec<String> = listing(&out).into_iter().map(|(n, _)| n).collect();
        assert_eq!(
            names,
            ["a.png", "fluoreg-outputs-register.json", "mine.txt"]
        );
        assert_eq!(
            std::fs::read_to_string(out.join("sub/c.png")).unwrap(),
            "c2"
        );
        let manifest = read_manifest(&out.join("fluoreg-outputs-register.json")).unwrap();
        let files: Vec<&str> = manifest.files.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(files, ["a.png", "sub/c.png"]);
        assert_eq!(manifest.files[0].bytes, 2);
        // No staging folder is left beside or inside the folder.
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_failed_run_leaves_the_previous_set_whole_and_no_staging() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        let set = OutputSet::begin(&out, "simulate").unwrap();
        write(&out.join("ap.png"), "old").unwrap();
        write(&out.join("case.toml"), "old").unwrap();
        set.commit().unwrap();
        let before = listing(&out);

        let set = OutputSet::begin(&out, "simulate").unwrap();
        write(&out.join("ap.png"), "new").unwrap();
        let e = crate::atomic_write(&out.join("case.toml"), |w| {
            w.write_all(b"ha")?;
            Err(std::io::Error::other("No space left on device"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("case.toml"), "{e}");
        drop(set);
        assert_eq!(listing(&out), before);
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 1);
        // A folder the failed run made is removed again.
        let fresh = root.path().join("fresh");
        drop(OutputSet::begin(&fresh, "simulate").unwrap());
        assert!(!fresh.exists());
    }

    #[test]
    fn a_folder_in_the_way_is_refused_before_anything_moves() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        let set = OutputSet::begin(&out, "register").unwrap();
        write(&out.join("a.png"), "old").unwrap();
        set.commit().unwrap();
        std::fs::create_dir_all(out.join("b.png")).unwrap();
        std::fs::write(out.join("c.png"), "a file where a folder goes").unwrap();
        for name in ["b.png", "c.png/d.png"] {
            let set = OutputSet::begin(&out, "register").unwrap();
            write(&out.join("a.png"), "new").unwrap();
            write(&out.join(name), "x").unwrap();
            let e = set.commit().unwrap_err().to_string();
            assert!(e.contains("nothing in") && e.contains("was changed"), "{e}");
            assert_eq!(std::fs::read_to_string(out.join("a.png")).unwrap(), "old");
            assert!(out.join("fluoreg-outputs-register.json").exists());
            assert_eq!(
                std::fs::read_dir(root.path()).unwrap().count(),
                1,
                "no staging"
            );
        }
    }

    #[test]
    fn a_move_that_fails_names_what_was_replaced_and_what_is_staged() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        let mut set = OutputSet::begin(&out, "register").unwrap();
        write(&out.join("a.png"), "a").unwrap();
        write(&out.join("b.png"), "b").unwrap();
        write(&out.join("c.png"), "c").unwrap();
        // A folder that appears in the way after the checks (another program's): the rename
        // of b.png fails part-way through the set.
        std::fs::create_dir_all(out.join("b.png")).unwrap();
        std::fs::write(out.join("b.png/x"), "in the way").unwrap();
        let files = set.forget();
        let manifest = set.write_manifest(&files).unwrap();
        let e = set
            .move_into_place(&files, manifest.as_deref())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("failed at b.png")
                && e.contains("moved in: a.png")
                && e.contains("not moved: b.png, c.png"),
            "{e}"
        );
        assert!(!out.join("fluoreg-outputs-register.json").exists());
    }

    #[test]
    fn other_commands_files_and_unlisted_files_are_never_removed() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        let set = OutputSet::begin(&out, "simulate").unwrap();
        write(&out.join("ap.png"), "view").unwrap();
        set.commit().unwrap();
        let set = OutputSet::begin(&out, "register").unwrap();
        write(&out.join("ap.png"), "not a view").unwrap();
        write(&out.join("result.json"), "1").unwrap();
        set.commit().unwrap();
        let set = OutputSet::begin(&out, "register").unwrap();
        write(&out.join("result.json"), "2").unwrap();
        let done = set.commit().unwrap();
        // The register run's ap.png is the simulate run's too: kept.
        assert!(done.removed.is_empty(), "{:?}", done.removed);
        assert!(out.join("ap.png").exists());
    }

    #[test]
    fn a_stale_staging_folder_of_a_dead_process_is_swept() {
        if !Path::new("/proc/self").exists() {
            return;
        }
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        std::fs::create_dir_all(&out).unwrap();
        // Process ids stop well below 2^22 on Linux.
        let stale = root.path().join(".out.staging-4194305-0");
        std::fs::create_dir(&stale).unwrap();
        std::fs::write(stale.join("half.png"), "x").unwrap();
        let set = OutputSet::begin(&out, "register").unwrap();
        assert!(!stale.exists());
        drop(set);
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_second_set_on_one_folder_is_refused_and_names_outside_it_are_not_staged() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        let set = OutputSet::begin(&out, "register").unwrap();
        let e = OutputSet::begin(&out.join("."), "register").unwrap_err();
        assert!(e.to_string().contains("already"), "{e}");
        let elsewhere = root.path().join("elsewhere.txt");
        write(&elsewhere, "x").unwrap();
        assert!(elsewhere.exists());
        assert!(set.staged_path(&elsewhere).is_err());
        drop(set);
    }

    #[test]
    fn manifest_names_that_leave_the_folder_are_ignored() {
        assert!(relative_from_manifest("../x").is_none());
        assert!(relative_from_manifest("/etc/passwd").is_none());
        assert_eq!(
            relative_from_manifest("a/b.png"),
            Some(PathBuf::from("a/b.png"))
        );
    }
}
