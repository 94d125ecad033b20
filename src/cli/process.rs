//! The process around a command: a private runtime folder for Mesa's Vulkan probe and a quiet
//! end when stdout's reader has gone. Nothing about arms or sweeps.

use std::path::PathBuf;

/// Mesa's Vulkan drivers ask libwayland for a display while wgpu probes the adapters, and
/// libwayland prints `error: XDG_RUNTIME_DIR is invalid or not set in the environment.` when
/// the variable is unset or not an absolute path (ssh sessions, Slurm jobs, containers). That
/// "error" is none, the probe goes on and the run succeeds, but a user reads it as one. Such a
/// process gets, for its lifetime, a private empty runtime folder (mode 0700, removed on drop):
/// libwayland finds no display there and says nothing. A valid variable is left alone.
pub struct PrivateRuntimeDir(Option<PathBuf>);

impl PrivateRuntimeDir {
    /// The folder this process would make.
    fn path() -> PathBuf {
        std::env::temp_dir().join(format!("flexsweep-runtime-{}", std::process::id()))
    }

    pub fn install() -> Self {
        let valid = std::env::var_os("XDG_RUNTIME_DIR")
            .map(PathBuf::from)
            .is_some_and(|p| p.is_absolute() && p.is_dir());
        let dir = Self::path();
        if valid || !dir.is_absolute() {
            return PrivateRuntimeDir(None);
        }
        let mut builder = std::fs::DirBuilder::new();
        #[cfg(unix)]
        std::os::unix::fs::DirBuilderExt::mode(&mut builder, 0o700);
        // A folder of that name already there is not ours: then Mesa may still print its line.
        match builder.create(&dir) {
            Ok(()) => {
                // Before any thread of ours reads the environment (main has not started one).
                std::env::set_var("XDG_RUNTIME_DIR", &dir);
                PrivateRuntimeDir(Some(dir))
            }
            Err(_) => PrivateRuntimeDir(None),
        }
    }
}

impl Drop for PrivateRuntimeDir {
    fn drop(&mut self) {
        if let Some(dir) = &self.0 {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// `sweep ... | head`: once the reader has gone, `println!` panics with "failed printing to
/// stdout: Broken pipe". The reader has what it wanted, so, like ripgrep, end quietly with exit 0
/// (removing the private runtime folder, whose drop will not run). Other panics, and other write
/// errors (a full disk), keep the default report.
pub fn end_quietly_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.starts_with("failed printing to std") && message.contains("Broken pipe") {
            let ours = PrivateRuntimeDir::path();
            if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| d == ours) {
                let _ = std::fs::remove_dir_all(ours);
            }
            std::process::exit(0);
        }
        default(info)
    }));
}
