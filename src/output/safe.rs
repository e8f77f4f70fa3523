//! Where outputs go, made safe for hostile paths and interruptions (issue 15).
//!
//! - [`check_file`] and [`OutputDir::check`] validate an output path before
//!   any work starts: a folder that cannot be written, a directory given for
//!   a file, a special file (device, FIFO, socket), a file given for a
//!   folder, or a folder holding files neumann did not write is refused
//!   then, with the flag named, not after an hour of computation.
//! - [`write_atomic`] writes a regular file through a temporary beside its
//!   target and a rename, so a reader never sees half a file; a symbolic
//!   link is written through (its target is replaced, the link kept); a
//!   special file is refused; `-` is standard output.
//! - Every temporary is registered while it exists ([`Temporary`]): it is
//!   removed on every error path (by `Drop`) and, after
//!   [`remove_temporaries_on_signal`], on SIGINT, SIGTERM and SIGHUP.
//! - A multi-file output (render's images, solve's camera views) is written
//!   into a staged folder ([`OutputDir::stage`]) that replaces the target
//!   folder as a whole when complete ([`StagedDir::commit`]): a reader sees
//!   the old set or the new one, never a mixture, and no stale file of an
//!   earlier run stays beside the new ones.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

/// Temporaries (files and folders) that exist now; the signal handler
/// removes them all.
static TEMPORARIES: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Distinguishes the temporaries of one process (threads write in parallel).
static NEXT: AtomicU64 = AtomicU64::new(0);

fn registry() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    TEMPORARIES.lock().unwrap_or_else(|p| p.into_inner())
}

fn remove_path(p: &Path) {
    match std::fs::symlink_metadata(p) {
        Ok(m) if m.is_dir() => {
            let _ = std::fs::remove_dir_all(p);
        }
        Ok(_) => {
            let _ = std::fs::remove_file(p);
        }
        Err(_) => {}
    }
}

/// A temporary file or folder: registered while it exists, removed when
/// dropped unless [`Temporary::keep`] said it has been renamed into place.
#[derive(Debug)]
pub struct Temporary {
    path: PathBuf,
    armed: bool,
}

impl Temporary {
    /// A fresh name beside `target` (`NAME.tmpPID-N`), registered; nothing
    /// is created yet. Registration comes first, so an interruption between
    /// it and the creation leaves nothing behind.
    pub fn beside(target: &Path) -> Self {
        let mut name = target
            .file_name()
            .map(|n| n.to_os_string())
            .unwrap_or_default();
        name.push(format!(
            ".tmp{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let path = target.with_file_name(name);
        registry().push(path.clone());
        Temporary { path, armed: true }
    }

    /// Where it is.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// It has been renamed into place: nothing to remove any more.
    pub fn keep(mut self) {
        self.armed = false;
        registry().retain(|p| p != &self.path);
    }
}

impl Drop for Temporary {
    fn drop(&mut self) {
        if self.armed {
            remove_path(&self.path);
            registry().retain(|p| p != &self.path);
        }
    }
}

/// Installs (once) a handler of SIGINT, SIGTERM and SIGHUP that removes
/// every registered temporary and exits with 128 + the signal number, the
/// status a shell reports for a process killed by it. The binary calls it
/// first thing; a library user who wants the same calls it too.
pub fn remove_temporaries_on_signal() -> Result<()> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    static INSTALLED: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    if INSTALLED.get().is_some() {
        return Ok(());
    }
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP])
        .map_err(|e| Error::io("(signal handler)", e))?;
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            // Held until the exit: a thread about to register a new
            // temporary blocks instead of creating it.
            let held = registry();
            for p in held.iter() {
                remove_path(p);
            }
            std::process::exit(128 + sig);
        }
    });
    let _ = INSTALLED.set(());
    Ok(())
}

/// What a path names now, for the messages.
fn kind_of(m: &std::fs::Metadata) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    let t = m.file_type();
    if t.is_dir() {
        "a folder"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_char_device() || t.is_block_device() {
        "a device"
    } else {
        "not a regular file"
    }
}

/// The file a write to `path` lands in: symbolic links followed (up to 40,
/// as the kernel does); `Err` with the reason when that is not a regular
/// file or absent.
fn resolve_target(path: &Path) -> std::result::Result<PathBuf, String> {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::symlink_metadata(&p) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(p),
            Err(e) => return Err(format!("cannot inspect {}: {e}", p.display())),
            Ok(m) if m.file_type().is_symlink() => {
                let link = std::fs::read_link(&p)
                    .map_err(|e| format!("cannot read the link {}: {e}", p.display()))?;
                p = match p.parent() {
                    Some(dir) => dir.join(link),
                    None => link,
                };
            }
            Ok(m) if m.is_file() => return Ok(p),
            Ok(m) => {
                return Err(format!(
                    "{} is {}; neumann writes regular files only (give a file path, or `-` for standard output)",
                    p.display(),
                    kind_of(&m)
                ))
            }
        }
    }
    Err(format!(
        "{}: too many levels of symbolic links",
        path.display()
    ))
}

/// The folder a new entry `path` would be created in.
fn parent_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Whether a file can be created in `dir` (a probe file, created and
/// removed: permission bits do not tell for root or network filesystems).
fn probe_writable(dir: &Path) -> std::result::Result<(), String> {
    match std::fs::metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(format!(
                "the folder {} does not exist; create it first",
                dir.display()
            ))
        }
        Err(e) => return Err(format!("cannot inspect the folder {}: {e}", dir.display())),
        Ok(m) if !m.is_dir() => return Err(format!("{} is not a folder", dir.display())),
        Ok(_) => {}
    }
    let probe = Temporary::beside(&dir.join(".neumann-write-check"));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(probe.path())
        .map(|_| ())
        .map_err(|e| format!("cannot write in the folder {}: {e}", dir.display()))
}

/// Checks, before any work, that `path` (the value of `flag`) can take a
/// file: `-` (standard output), or an absent or regular file (through
/// symbolic links) in a writable folder.
pub fn check_file(flag: &str, path: &Path) -> Result<()> {
    if path == Path::new("-") {
        return Ok(());
    }
    let target = resolve_target(path).map_err(|r| Error::config(flag, r))?;
    probe_writable(parent_of(&target)).map_err(|r| Error::config(flag, r))
}

/// Writes bytes to `path` safely: standard output for `-`; otherwise the
/// regular file `path` names (through symbolic links) is replaced by a
/// temporary beside it and a rename, so no reader sees half a file and an
/// error or a signal leaves no temporary. A special file (device, FIFO,
/// socket) or a folder is refused, not replaced.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    if path == Path::new("-") {
        let mut out = std::io::stdout().lock();
        return match out.write_all(bytes).and_then(|_| out.flush()) {
            // The reader stopped early (`| head`): what it wanted it has.
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
            r => r.map_err(|e| Error::io("(standard output)", e)),
        };
    }
    let target = resolve_target(path).map_err(|r| Error::io(path, std::io::Error::other(r)))?;
    let tmp = Temporary::beside(&target);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(tmp.path())
        .map_err(|e| Error::io(path, e))?;
    f.write_all(bytes).map_err(|e| Error::io(path, e))?;
    drop(f);
    // A replaced file keeps its permissions.
    if let Ok(m) = std::fs::metadata(&target) {
        let _ = std::fs::set_permissions(tmp.path(), m.permissions());
    }
    #[cfg(feature = "faults")]
    stall_for_tests(&target);
    std::fs::rename(tmp.path(), &target).map_err(|e| Error::io(path, e))?;
    tmp.keep();
    Ok(())
}

/// `--features faults` only: with `NEUMANN_FAULT_STALL_WRITE` set, a write
/// stops before its rename, says so on stderr and waits, so a test can
/// interrupt a command mid-write deterministically.
#[cfg(feature = "faults")]
fn stall_for_tests(target: &Path) {
    if std::env::var_os("NEUMANN_FAULT_STALL_WRITE").is_some() {
        eprintln!("fault: stalled writing {}", target.display());
        loop {
            std::thread::sleep(std::time::Duration::from_secs(1));
        }
    }
}

/// An output folder, checked before the work: absent (it is created, with
/// its parents), or a folder that holds only files neumann's command writes
/// there (an earlier run's, replaced as a whole).
#[derive(Clone, Debug)]
pub struct OutputDir {
    path: PathBuf,
    owns: fn(&str) -> bool,
}

/// The files one command writes in its output folder, by name.
pub mod owned {
    /// Leftovers of an interrupted older version (`NAME.tmpPID…`) and JSON
    /// (a `--json` file kept inside the folder) belong to every command.
    fn common(name: &str) -> bool {
        name.contains(".tmp") || name.ends_with(".json")
    }

    /// `bounce_K.exr` for a number K.
    fn bounce_exr(name: &str) -> bool {
        name.strip_prefix("bounce_")
            .and_then(|s| s.strip_suffix(".exr"))
            .is_some_and(|k| !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()))
    }

    /// `render --out`.
    pub fn render(name: &str) -> bool {
        common(name)
            || bounce_exr(name)
            || ["rest.exr", "total.exr", "stderr_total.exr", "preview.png"].contains(&name)
    }

    /// `solve --out`.
    pub fn solve(name: &str) -> bool {
        common(name) || bounce_exr(name) || ["total.exr", "preview.png"].contains(&name)
    }

    /// `operator --out`.
    pub fn operator(name: &str) -> bool {
        common(name) || ["T.mtx", "patches.csv"].contains(&name)
    }

    /// An experiment's results folder: JSON, CSV, images, plots and pages
    /// (`src/experiment.rs`); notes a user keeps there (`.md`, `.txt`) are
    /// not, so such a folder is refused rather than replaced.
    pub fn experiment(name: &str) -> bool {
        common(name)
            || [".csv", ".exr", ".png", ".svg", ".html", ".mtx"]
                .iter()
                .any(|ext| name.ends_with(ext))
    }

    /// `calibrate --out`.
    pub fn calibrate(name: &str) -> bool {
        common(name) || ["qq_p_values.svg", "qq_p_values.png"].contains(&name)
    }
}

impl OutputDir {
    /// Checks `path` (the value of `flag`) before any work; `owns` tells
    /// the names of the files the command writes there.
    pub fn check(flag: &str, path: &Path, owns: fn(&str) -> bool) -> Result<OutputDir> {
        let bad = |r: String| Error::config(flag, r);
        let path = match std::fs::canonicalize(path) {
            Ok(p) => p,
            Err(_) => path.to_path_buf(),
        };
        if path.file_name().is_none() {
            return Err(bad(format!(
                "{} cannot be replaced as a whole; name a folder inside it",
                path.display()
            )));
        }
        match std::fs::metadata(&path) {
            Ok(m) if !m.is_dir() => {
                return Err(bad(format!(
                    "{} exists and is {}, not a folder; give a folder name (it is created), or move the file away",
                    path.display(),
                    if m.is_file() { "a file" } else { kind_of(&m) }
                )))
            }
            Ok(_) => {
                let foreign = foreign_entries(&path, owns).map_err(bad)?;
                if let Some(first) = foreign.first() {
                    return Err(bad(format!(
                        "{} holds `{first}`{} that this command does not write; the folder is replaced as a whole when the new files are complete, so give a new or empty folder, or one an earlier run of this command wrote",
                        path.display(),
                        match foreign.len() {
                            1 => String::new(),
                            n => format!(" and {} more entries", n - 1),
                        }
                    )));
                }
            }
            Err(_) => {}
        }
        // The nearest existing ancestor must take the new folder.
        let mut up = parent_of(&path).to_path_buf();
        while !up.exists() {
            match up.parent() {
                Some(p) if !p.as_os_str().is_empty() => up = p.to_path_buf(),
                _ => {
                    up = PathBuf::from(".");
                    break;
                }
            }
        }
        probe_writable(&up).map_err(bad)?;
        Ok(OutputDir { path, owns })
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Creates the staged folder beside the target (its parents created),
    /// registered as a temporary: write the output set into
    /// [`StagedDir::path`], then [`StagedDir::commit`].
    pub fn stage(&self) -> Result<StagedDir> {
        let parent = parent_of(&self.path);
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        let tmp = Temporary::beside(&self.path);
        std::fs::create_dir(tmp.path()).map_err(|e| Error::io(tmp.path(), e))?;
        Ok(StagedDir {
            tmp,
            target: self.clone(),
        })
    }
}

/// Entries of `dir` that are not regular files `owns` accepts.
fn foreign_entries(dir: &Path, owns: fn(&str) -> bool) -> std::result::Result<Vec<String>, String> {
    let mut out = Vec::new();
    let entries =
        std::fs::read_dir(dir).map_err(|e| format!("cannot list {}: {e}", dir.display()))?;
    for e in entries {
        let e = e.map_err(|e| format!("cannot list {}: {e}", dir.display()))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let is_file = e.file_type().map(|t| t.is_file()).unwrap_or(false);
        if !(is_file && owns(&name)) {
            out.push(if is_file { name } else { format!("{name}/") });
        }
    }
    out.sort();
    Ok(out)
}

/// An output set being written; removed if dropped before
/// [`StagedDir::commit`].
#[derive(Debug)]
pub struct StagedDir {
    tmp: Temporary,
    target: OutputDir,
}

impl StagedDir {
    /// Where to write the files.
    pub fn path(&self) -> &Path {
        self.tmp.path()
    }

    /// The folder it will become.
    pub fn target(&self) -> &Path {
        &self.target.path
    }

    /// Puts the complete set in place: renamed to the target, or swapped
    /// with an earlier run's folder (whose files are then removed, so none
    /// of them stays beside the new set).
    pub fn commit(self) -> Result<()> {
        let target = &self.target.path;
        if std::fs::symlink_metadata(target).is_ok() {
            // Checked again: the folder may have changed since the work began.
            let foreign = foreign_entries(target, self.target.owns)
                .map_err(|r| Error::io(target, std::io::Error::other(r)))?;
            if !foreign.is_empty() {
                return Err(Error::io(
                    target,
                    std::io::Error::other(format!(
                        "the folder gained entries this command does not write ({}) while it ran; the new set is not put in place",
                        foreign.join(", ")
                    )),
                ));
            }
            let old = Temporary::beside(target);
            std::fs::rename(target, old.path()).map_err(|e| Error::io(target, e))?;
            if let Err(e) = std::fs::rename(self.tmp.path(), target) {
                let _ = std::fs::rename(old.path(), target);
                old.keep();
                return Err(Error::io(target, e));
            }
            self.tmp.keep();
            drop(old); // removes the earlier set
        } else {
            std::fs::rename(self.tmp.path(), target).map_err(|e| Error::io(target, e))?;
            self.tmp.keep();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn listing(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn write_atomic_goes_through_a_symlink_and_leaves_no_temporary() {
        let d = tempfile::tempdir().unwrap();
        let target = d.path().join("real.json");
        std::fs::write(&target, "old").unwrap();
        let link = d.path().join("link.json");
        std::os::unix::fs::symlink("real.json", &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
        assert_eq!(listing(d.path()), ["link.json", "real.json"]);
    }

    #[test]
    fn write_atomic_refuses_a_fifo_and_a_folder_without_leftovers() {
        let d = tempfile::tempdir().unwrap();
        let fifo = d.path().join("pipe");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        if made {
            let e = write_atomic(&fifo, b"x").unwrap_err().to_string();
            assert!(e.contains("FIFO"), "{e}");
            let e = check_file("--json", &fifo).unwrap_err().to_string();
            assert!(e.contains("--json") && e.contains("FIFO"), "{e}");
        }
        let sub = d.path().join("sub");
        std::fs::create_dir(&sub).unwrap();
        let e = write_atomic(&sub, b"x").unwrap_err().to_string();
        assert!(e.contains("a folder"), "{e}");
        let mut expected = vec!["sub".to_string()];
        if made {
            expected.insert(0, "pipe".into());
        }
        assert_eq!(listing(d.path()), expected);
    }

    #[test]
    fn check_file_names_a_missing_folder() {
        let d = tempfile::tempdir().unwrap();
        let e = check_file("--json", &d.path().join("no/such/r.json"))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("--json: ") && e.contains("does not exist"),
            "{e}"
        );
        assert!(check_file("--json", &d.path().join("r.json")).is_ok());
        assert!(check_file("--json", Path::new("-")).is_ok());
        assert!(listing(d.path()).is_empty(), "the probe was left behind");
    }

    #[test]
    fn staged_folder_replaces_an_earlier_set_whole() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("o");
        std::fs::create_dir(&out).unwrap();
        for k in 0..9 {
            std::fs::write(out.join(format!("bounce_{k}.exr")), "old").unwrap();
        }
        let dir = OutputDir::check("--out", &out, owned::render).unwrap();
        let staged = dir.stage().unwrap();
        for k in 0..3 {
            std::fs::write(staged.path().join(format!("bounce_{k}.exr")), "new").unwrap();
        }
        staged.commit().unwrap();
        assert_eq!(
            listing(&out),
            ["bounce_0.exr", "bounce_1.exr", "bounce_2.exr"]
        );
        assert_eq!(listing(d.path()), ["o"]);
        // Dropped before commit: nothing stays.
        let staged = dir.stage().unwrap();
        std::fs::write(staged.path().join("total.exr"), "x").unwrap();
        drop(staged);
        assert_eq!(listing(d.path()), ["o"]);
        assert_eq!(listing(&out).len(), 3);
    }

    #[test]
    fn output_dir_refuses_foreign_files_and_a_file() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("notes.txt"), "mine").unwrap();
        let e = OutputDir::check("--out", d.path(), owned::render)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--out: ") && e.contains("`notes.txt`"), "{e}");
        let e = OutputDir::check("--out", &d.path().join("notes.txt"), owned::render)
            .unwrap_err()
            .to_string();
        assert!(e.contains("is a file, not a folder"), "{e}");
        std::fs::create_dir(d.path().join("total.exr")).unwrap();
        std::fs::remove_file(d.path().join("notes.txt")).unwrap();
        let e = OutputDir::check("--out", d.path(), owned::render)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`total.exr/`"), "{e}");
    }
}
