//! What a run owns on disk, and the checks that protect what it does not: the run directory
//! (created exclusively, never reused), the per-rig and per-run lock files, and the free-space
//! checks made before any output is opened, and the rig's baseline file (loaded at start,
//! saved atomically).
//!
//! Locks are `flock(2)` locks on small files holding the owner's pid: the kernel drops them
//! when the process dies (kill -9 included), so a stale lock file never blocks a restart, and
//! a live one is refused with the pid that holds it.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::monitor::Baseline;

/// The lock file inside a running daemon's run directory.
pub const RUN_LOCK: &str = "run.lock";
/// Mode of the run directory and other directories the daemon creates: group-readable
/// (the `rotorwatch` group of consumers and operators), nothing for others.
pub const DIR_MODE: u32 = 0o750;
/// Mode of every file the daemon writes.
pub const FILE_MODE: u32 = 0o640;

/// A held `flock` on a file holding our pid; released when dropped or when the process dies.
#[derive(Debug)]
pub struct Lock {
    path: PathBuf,
    _file: File,
}

impl Lock {
    /// Takes the lock at `path` (creating the file, 0640), or says who holds it.
    pub fn acquire(path: &Path, what: &str) -> Result<Self> {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(FILE_MODE)
            .open(path)
            .with_context(|| format!("{}: cannot open the {what} lock", path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let pid = std::fs::read_to_string(path)
                    .ok()
                    .map(|s| s.trim().to_string())
                    .filter(|s| !s.is_empty())
                    .unwrap_or_else(|| "unknown".into());
                bail!(
                    "{what} is already running (pid {pid}, lock {})",
                    path.display()
                );
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("{}: cannot lock", path.display()))
            }
        }
        // Ours now: the pid inside is for the message above; the lock itself is the flock.
        file.set_len(0)
            .and_then(|_| file.write_all(format!("{}\n", std::process::id()).as_bytes()))
            .with_context(|| format!("{}: cannot write the pid", path.display()))?;
        Ok(Self {
            path: path.into(),
            _file: file,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Whether `lock` is held by a live process (the file exists and cannot be locked now).
pub fn lock_held(lock: &Path) -> Option<String> {
    let f = OpenOptions::new().read(true).write(true).open(lock).ok()?;
    match f.try_lock() {
        Ok(()) => None,
        Err(_) => Some(
            std::fs::read_to_string(lock)
                .map(|s| s.trim().to_string())
                .unwrap_or_default(),
        ),
    }
}

/// The running daemon's run directory that `path` is (or is inside), with its pid.
pub fn running_dir_containing(path: &Path) -> Option<(PathBuf, String)> {
    // The deepest existing ancestor, canonical (so `..` and symlinks cannot hide one).
    let mut p = path.to_path_buf();
    let existing = loop {
        if let Ok(c) = std::fs::canonicalize(&p) {
            break c;
        }
        if !p.pop() {
            return None;
        }
    };
    existing
        .ancestors()
        .find_map(|a| lock_held(&a.join(RUN_LOCK)).map(|pid| (a.to_path_buf(), pid)))
}

/// A run directory being claimed: where, and whether its name may take a suffix.
#[derive(Debug, Clone, PartialEq)]
pub enum RunDir {
    /// `--out`: exactly this path, which must not exist or be an empty directory.
    Exact(PathBuf),
    /// The default: `<parent>/<stem>`, or `<stem>-2`, `-3`, ... if that exists (two starts
    /// within one second).
    Unique { parent: PathBuf, stem: String },
}

impl RunDir {
    /// The path that will be tried first (for messages and checks before the claim).
    pub fn first(&self) -> PathBuf {
        match self {
            RunDir::Exact(p) => p.clone(),
            RunDir::Unique { parent, stem } => parent.join(stem),
        }
    }

    /// Refusals that need no file to be created: an output inside a running daemon's run
    /// directory, or an `--out` that already holds files.
    pub fn check(&self) -> Result<()> {
        // A unique name may exist already (it takes a suffix then): its parent is what counts.
        let p = match self {
            RunDir::Exact(p) => p.clone(),
            RunDir::Unique { parent, .. } => parent.clone(),
        };
        if let Some((dir, pid)) = running_dir_containing(&p) {
            bail!("{}: inside the run directory {} of a running rotorwatch (pid {pid}); give another --out", p.display(), dir.display());
        }
        if let RunDir::Exact(p) = self {
            if let Ok(mut entries) = std::fs::read_dir(p) {
                if entries.next().is_some() {
                    bail!("{}: the run directory exists and is not empty; rotorwatch never reuses one (give a new --out)", p.display());
                }
            } else if p.exists() {
                bail!("{}: exists and is not a directory", p.display());
            }
        }
        Ok(())
    }

    /// Creates the run directory exclusively (0750) and takes its run lock; returns both.
    pub fn claim(&self) -> Result<(PathBuf, Lock)> {
        self.check()?;
        let make_parent = |d: &Path| {
            std::fs::create_dir_all(d).with_context(|| format!("{}: cannot create", d.display()))
        };
        let dir = match self {
            RunDir::Exact(p) => {
                if let Some(parent) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                    make_parent(parent)?;
                }
                match std::fs::create_dir(p) {
                    Ok(()) => {}
                    // An empty directory made for us (checked above): ours from here on.
                    Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && p.is_dir() => {}
                    Err(e) => {
                        return Err(e).with_context(|| {
                            format!("{}: cannot create the run directory", p.display())
                        })
                    }
                }
                p.clone()
            }
            RunDir::Unique { parent, stem } => {
                make_parent(parent)?;
                let mut k = 1;
                loop {
                    let p = if k == 1 {
                        parent.join(stem)
                    } else {
                        parent.join(format!("{stem}-{k}"))
                    };
                    match std::fs::create_dir(&p) {
                        Ok(()) => break p,
                        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && k < 1000 => {
                            k += 1
                        }
                        Err(e) => {
                            return Err(e).with_context(|| {
                                format!("{}: cannot create the run directory", p.display())
                            })
                        }
                    }
                }
            }
        };
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(DIR_MODE))
            .with_context(|| format!("{}: cannot set mode 0750", dir.display()))?;
        let lock = Lock::acquire(
            &dir.join(RUN_LOCK),
            &format!("a rotorwatch run in {}", dir.display()),
        )?;
        // Between check() and the lock another daemon may have claimed the same empty --out:
        // it holds the lock then, and acquire() refused. If we got the lock but the directory
        // holds another's files, it is not ours either.
        let foreign = std::fs::read_dir(&dir)
            .map(|es| es.filter_map(|e| e.ok()).any(|e| e.file_name() != RUN_LOCK))
            .unwrap_or(false);
        if foreign {
            bail!(
                "{}: the run directory is not empty; rotorwatch never reuses one",
                dir.display()
            );
        }
        Ok((dir, lock))
    }
}

/// Bytes free for an unprivileged writer on the filesystem holding `path` (or its deepest
/// existing ancestor).
pub fn free_bytes(path: &Path) -> Option<u64> {
    let mut p = path.to_path_buf();
    while !p.exists() {
        if !p.pop() {
            p = PathBuf::from(".");
            break;
        }
    }
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).ok()?;
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path and `s` a properly sized out-parameter.
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut s) };
    (rc == 0).then(|| s.f_bavail as u64 * s.f_frsize as u64)
}

/// Refuses to start when the filesystem holding `dir` has less than `min_free` bytes free.
pub fn check_free(dir: &Path, min_free: u64, key: &str) -> Result<()> {
    if let Some(free) = free_bytes(dir) {
        if free < min_free {
            bail!(
                "{}: {} free, less than {key} = {} ({}); free some space or lower {key}",
                dir.display(),
                human_bytes(free),
                min_free,
                human_bytes(min_free)
            );
        }
    }
    Ok(())
}

/// "1.5 GB" style, decimal units.
pub fn human_bytes(b: u64) -> String {
    let b = b as f64;
    match b {
        b if b >= 1e9 => format!("{:.2} GB", b / 1e9),
        b if b >= 1e6 => format!("{:.1} MB", b / 1e6),
        b if b >= 1e3 => format!("{:.1} kB", b / 1e3),
        b => format!("{b} B"),
    }
}

/// The baseline at `path`, or a new one if there is none yet.
pub fn load_baseline(path: &Path, band_rpm: f64) -> Result<Baseline> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Baseline::from_json(
            &text,
            &path.display().to_string(),
            band_rpm,
        )?),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Baseline::new(band_rpm)),
        Err(e) => Err(e).with_context(|| format!("{}: cannot read the baseline", path.display())),
    }
}

/// Saves the baseline atomically and durably (a synced temporary file renamed over it), 0640.
pub fn save_baseline(path: &Path, b: &Baseline) -> Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    // Atomic and durable: a crash or power loss leaves one baseline or the other, never a torn
    // file. 0640: a baseline is the rig's, not every user's.
    crate::recording::write_atomic(path, b.to_json().as_bytes())
        .with_context(|| format!("{}: cannot save the baseline", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rw-storage-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_lock_is_exclusive_names_its_pid_and_is_free_again_once_dropped() {
        let d = tmp("lock");
        let p = d.join("rig.lock");
        let a = Lock::acquire(&p, "rig 'x'").unwrap();
        let e = Lock::acquire(&p, "rig 'x'").unwrap_err().to_string();
        assert!(
            e.contains(&format!("pid {}", std::process::id())) && e.contains("rig 'x'"),
            "{e}"
        );
        assert_eq!(
            std::fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o640
        );
        drop(a);
        Lock::acquire(&p, "rig 'x'").unwrap();
    }

    #[test]
    fn unique_run_dirs_within_one_second_get_suffixes_and_are_0750() {
        let d = tmp("unique");
        let spec = RunDir::Unique {
            parent: d.join("runs"),
            stem: "20261216-120000-rig1".into(),
        };
        let (a, _la) = spec.claim().unwrap();
        let (b, _lb) = spec.claim().unwrap();
        let (c, _lc) = spec.claim().unwrap();
        assert_eq!(a, d.join("runs/20261216-120000-rig1"));
        assert_eq!(b, d.join("runs/20261216-120000-rig1-2"));
        assert_eq!(c, d.join("runs/20261216-120000-rig1-3"));
        assert_eq!(
            std::fs::metadata(&a).unwrap().permissions().mode() & 0o777,
            0o750
        );
    }

    #[test]
    fn an_exact_run_dir_is_refused_when_it_holds_files_or_lies_in_a_running_dir() {
        let d = tmp("exact");
        // An empty directory made for us is taken; one with files never.
        std::fs::create_dir_all(d.join("empty")).unwrap();
        let (_, lock) = RunDir::Exact(d.join("empty")).claim().unwrap();
        std::fs::create_dir_all(d.join("used")).unwrap();
        std::fs::write(d.join("used/results.mcap"), b"x").unwrap();
        let e = RunDir::Exact(d.join("used"))
            .claim()
            .unwrap_err()
            .to_string();
        assert!(e.contains("not empty"), "{e}");
        assert_eq!(
            std::fs::read(d.join("used/results.mcap")).unwrap(),
            b"x",
            "untouched"
        );
        // Inside the running one (its lock held): refused, naming it and our pid.
        let e = RunDir::Exact(d.join("empty/sub/run"))
            .claim()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("of a running rotorwatch") && e.contains(&std::process::id().to_string()),
            "{e}"
        );
        assert!(!d.join("empty/sub").exists(), "nothing created");
        // Once the lock is released (the daemon ended), the directory is an ordinary one.
        drop(lock);
        assert!(running_dir_containing(&d.join("empty/sub/run")).is_none());
    }

    #[test]
    fn free_space_is_read_and_a_floor_above_it_refuses() {
        let d = tmp("free");
        let free = free_bytes(&d.join("not/yet")).unwrap();
        assert!(free > 0);
        check_free(&d, 1, "recording.min_free_bytes").unwrap();
        let e = check_free(&d, u64::MAX, "recording.min_free_bytes")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("recording.min_free_bytes") && e.contains(&d.display().to_string()),
            "{e}"
        );
    }

    #[test]
    fn a_saved_baseline_is_private_complete_and_replaces_the_old_one_whole() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("rw-sinks-{}", std::process::id()));
        let p = dir.join("baselines/rig.json");
        let mut b = Baseline::new(50.0);
        save_baseline(&p, &b).unwrap();
        assert_eq!(
            std::fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o640
        );
        b = load_baseline(&p, 50.0).unwrap();
        save_baseline(&p, &b).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), b.to_json());
        assert!(
            !p.with_extension("json.tmp").exists(),
            "no temporary file is left"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
