//! Build facts for the run records (src/output/mod.rs `RunRecord`): the
//! compiler's version and, when the source is a git checkout, its commit and
//! whether it had uncommitted changes. Outside git (a tarball) they are
//! empty and the build goes on; nothing here can fail the build.
//!
//! Emitted as `cargo:rustc-env=`: NEUMANN_RUSTC_VERSION (`rustc --version`,
//! or `unknown`), NEUMANN_GIT_COMMIT (`git rev-parse HEAD`, or empty) and
//! NEUMANN_GIT_DIRTY (`true`/`false` from `git status --porcelain`, or
//! empty).

use std::path::{Path, PathBuf};
use std::process::Command;

/// Runs a command in `dir`; its trimmed stdout when it succeeds.
fn output(dir: &Path, program: &str, args: &[&str]) -> Option<String> {
    let out = Command::new(program)
        .args(args)
        .current_dir(dir)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// One line, safe as a `cargo:rustc-env` value.
fn one_line(s: &str) -> String {
    s.lines().next().unwrap_or("").trim().to_string()
}

fn main() {
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default());
    // Rerun when the build script or the crate's inputs change (never on
    // every build); the git files are added below when there is a checkout.
    for p in ["build.rs", "Cargo.toml", "Cargo.lock", "src", "assets"] {
        if manifest.join(p).exists() {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    println!("cargo:rerun-if-env-changed=RUSTC");

    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let rustc_version = output(&manifest, &rustc, &["--version"])
        .map(|v| one_line(&v))
        .filter(|v| !v.is_empty())
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=NEUMANN_RUSTC_VERSION={rustc_version}");

    // A checkout of this crate: git answers and tracks our Cargo.toml (not
    // an unrelated repository the sources happen to sit in).
    let git = |args: &[&str]| output(&manifest, "git", args);
    let checkout = git(&["ls-files", "--error-unmatch", "Cargo.toml"]).is_some();
    let (commit, dirty) = if checkout {
        (
            git(&["rev-parse", "HEAD"]).map(|c| one_line(&c)),
            git(&["--no-optional-locks", "status", "--porcelain"]).map(|s| !s.is_empty()),
        )
    } else {
        (None, None)
    };
    if checkout {
        // HEAD and the index live in the git dir (a worktree's own);
        // the branch HEAD points to and packed-refs in the common dir.
        let abs = |p: String| {
            let p = PathBuf::from(p);
            if p.is_absolute() {
                p
            } else {
                manifest.join(p)
            }
        };
        let git_dir = git(&["rev-parse", "--git-dir"]).map(abs);
        let common = git(&["rev-parse", "--git-common-dir"]).map(abs);
        let branch = git(&["symbolic-ref", "-q", "HEAD"]);
        let mut watch: Vec<PathBuf> = Vec::new();
        if let Some(d) = &git_dir {
            watch.push(d.join("HEAD"));
            watch.push(d.join("index"));
        }
        if let Some(c) = &common {
            watch.push(c.join("packed-refs"));
            if let Some(b) = &branch {
                watch.push(c.join(b));
            }
        }
        for p in watch.iter().filter(|p| p.exists()) {
            println!("cargo:rerun-if-changed={}", p.display());
        }
    }
    println!(
        "cargo:rustc-env=NEUMANN_GIT_COMMIT={}",
        commit.unwrap_or_default()
    );
    println!(
        "cargo:rustc-env=NEUMANN_GIT_DIRTY={}",
        dirty.map_or(String::new(), |d| d.to_string())
    );
}
