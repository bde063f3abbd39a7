//! Staging directories a run owns alone.
//!
//! A run claims `<dir>` by holding an exclusive `flock` on `<dir>.owner` for as long as it
//! writes there. The kernel drops the lock when the process dies, however it dies, so a
//! directory whose owner file is not locked is left over from a killed run: the next run
//! removes it. No pid is trusted (pids are reused).

use std::fs::{self, File};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use super::IndexError;
use crate::lake::{flock, open_lock_file, LakeError};

/// Where whole (unsharded) runs stage, under `.lake/`: one directory per run id.
pub(crate) const PRIVATE: &str = "staging";
/// Suffix of the file whose lock marks a staging directory as owned.
const OWNER: &str = "owner";

fn io<'a>(op: &'static str, path: &'a Path) -> impl FnOnce(std::io::Error) -> IndexError + 'a {
    move |source| IndexError::Lake(LakeError::Io { op, path: path.to_path_buf(), source })
}

fn owner_path(dir: &Path) -> PathBuf {
    let mut name = dir.file_name().unwrap_or_default().to_os_string();
    name.push(".");
    name.push(OWNER);
    dir.with_file_name(name)
}

/// A staging directory claimed by this process: empty when claimed, removed by [`Claim::release`].
#[derive(Debug)]
pub(crate) struct Claim {
    dir: PathBuf,
    _lock: File,
}

impl Claim {
    /// Claims `dir`, waiting while another live process owns it, and empties it (what is there
    /// was left by a killed or finished run of the same name).
    pub(crate) fn take(dir: PathBuf) -> Result<Claim, IndexError> {
        let parent = dir.parent().unwrap_or(Path::new("."));
        fs::create_dir_all(parent).map_err(io("creating", parent))?;
        let owner = owner_path(&dir);
        let mut told = false;
        let lock = loop {
            let file = open_lock_file(&owner).map_err(io("opening", &owner))?;
            if flock(&file, libc::LOCK_EX | libc::LOCK_NB).is_err() {
                if !told {
                    eprintln!("motionlake: waiting for {}, staged by another run", dir.display());
                    told = true;
                }
                flock(&file, libc::LOCK_EX).map_err(io("locking", &owner))?;
            }
            // A cleaner may have removed the owner file between our open and our lock: then the
            // lock guards nothing, so take it again on the file that is there now.
            let same = match (file.metadata(), fs::metadata(&owner)) {
                (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
                _ => false,
            };
            if same {
                break file;
            }
        };
        if fs::symlink_metadata(&dir).is_ok() {
            fs::remove_dir_all(&dir).map_err(io("removing", &dir))?;
        }
        fs::create_dir_all(&dir).map_err(io("creating", &dir))?;
        Ok(Claim { dir, _lock: lock })
    }

    /// The claimed directory.
    pub(crate) fn dir(&self) -> &Path {
        &self.dir
    }

    /// Removes the directory (if still there), then the owner file, still under the lock.
    pub(crate) fn release(self) -> Result<(), IndexError> {
        if fs::symlink_metadata(&self.dir).is_ok() {
            fs::remove_dir_all(&self.dir).map_err(io("removing", &self.dir))?;
        }
        remove_owner(&self.dir)
    }
}

/// Removes a staging directory's owner file (after the directory), if any.
pub(crate) fn remove_owner(dir: &Path) -> Result<(), IndexError> {
    let owner = owner_path(dir);
    match fs::remove_file(&owner) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(io("removing", &owner)(e)),
    }
}

/// Removes every directory under `root` that no live process owns; returns how many.
pub(crate) fn remove_orphans(root: &Path) -> Result<usize, IndexError> {
    let Ok(entries) = fs::read_dir(root) else { return Ok(0) };
    let mut removed = 0;
    for entry in entries.flatten() {
        let path = entry.path();
        let is_owner = path.extension().is_some_and(|e| e == OWNER);
        if is_owner {
            let dir = path.with_extension("");
            let Ok(file) = fs::OpenOptions::new().read(true).write(true).open(&path) else { continue };
            if flock(&file, libc::LOCK_EX | libc::LOCK_NB).is_err() {
                continue; // a live run
            }
            if fs::symlink_metadata(&dir).is_ok() {
                fs::remove_dir_all(&dir).map_err(io("removing", &dir))?;
                removed += 1;
            }
            fs::remove_file(&path).map_err(io("removing", &path))?;
        } else if path.is_dir() && fs::symlink_metadata(owner_path(&path)).is_err() {
            // Owner files are made before their directory and removed after it, so a directory
            // without one belongs to nobody.
            fs::remove_dir_all(&path).map_err(io("removing", &path))?;
            removed += 1;
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_claimed_directory_survives_cleaning_and_an_abandoned_one_does_not() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("staging");
        let live = Claim::take(root.join("run-a")).unwrap();
        fs::write(live.dir().join("part.parquet"), b"x").unwrap();
        // A killed run: its directory and owner file remain, nobody holds the lock.
        fs::create_dir_all(root.join("run-b")).unwrap();
        fs::write(root.join("run-b.owner"), b"").unwrap();
        // A directory whose owner file is gone.
        fs::create_dir_all(root.join("run-c")).unwrap();
        assert_eq!(remove_orphans(&root).unwrap(), 2);
        assert!(live.dir().join("part.parquet").exists(), "a live run's staging was removed");
        assert!(!root.join("run-b").exists() && !root.join("run-b.owner").exists() && !root.join("run-c").exists());
        live.release().unwrap();
        assert_eq!(fs::read_dir(&root).unwrap().count(), 0);
    }
}
