//! Finding Blender, or installing it: the `bpy` module from PyPI in a private virtual
//! environment, or a Blender executable the user names.
//!
//! [`Provisioner::provide`] resolves, in this order:
//! 1. an explicit path (`--blender PATH` or `SYNTHGEN_BLENDER`): a Blender 4.5 executable, or
//!    a Python interpreter (file name starting with `python`) that can `import bpy`;
//! 2. the virtual environment synthgen installed before, `<cache>/bpy-venv`;
//! 3. otherwise it creates that environment with CPython 3.11 and runs
//!    `pip install bpy==4.5.*` there (about 370 MB to download, 950 MB installed), saying
//!    what it does. Without CPython 3.11 or without network it stops with an error that
//!    says what to install.
//!
//! The version is checked when a worker starts: it reports `bpy.app.version_string`, which
//! must start with [`BLENDER_SERIES`].

use std::ffi::OsString;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use dataset_spec::RendererInfo;
use sha2::{Digest, Sha256};

use super::protocol::RenderSettings;

/// The Blender release series the worker script is written and tested against.
pub const BLENDER_SERIES: &str = "4.5";
/// The pip requirement that installs it.
pub const BPY_REQUIREMENT: &str = "bpy==4.5.*";
/// The CPython minor version `bpy` 4.5 wheels exist for.
const PYTHON_VERSION: &str = "3.11";
/// Written into the environment once `import bpy` worked there.
const READY_MARKER: &str = "synthgen-bpy-ready";

/// The worker script, embedded so that an installed `synthgen` binary needs no checkout.
const WORKER_SCRIPT: &str = include_str!("../../blender_scripts/worker.py");

/// How to start Blender.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Blender {
    /// A Python interpreter that has the `bpy` module.
    PythonModule {
        /// The interpreter, e.g. `<cache>/bpy-venv/bin/python`; it runs the worker script.
        python: PathBuf,
    },
    /// A Blender executable, run headless (`-b`).
    Executable {
        /// The `blender` program; its version is checked when a worker starts.
        path: PathBuf,
    },
}

impl Blender {
    /// The command that runs `script` inside this Blender, with nothing passed through a
    /// shell: `python script` or `blender -b --factory-startup --python script --`.
    pub fn command(&self, script: &Path) -> Command {
        match self {
            Blender::PythonModule { python } => {
                let mut command = Command::new(python);
                // Keep the user's own site-packages (another bpy, say) out of the worker.
                command.env("PYTHONNOUSERSITE", "1").arg(script);
                command
            }
            Blender::Executable { path } => {
                let mut command = Command::new(path);
                command.args(["-b", "--factory-startup", "--python-exit-code", "1", "--python"]).arg(script).arg("--");
                command
            }
        }
    }

    /// The program this Blender runs as.
    pub fn program(&self) -> &Path {
        match self {
            Blender::PythonModule { python } => python,
            Blender::Executable { path } => path,
        }
    }

    /// Starts this Blender once to ask for its build and data files (about a second).
    pub fn probe(&self) -> Result<BlenderInfo, ProvisionError> {
        let code = format!("PREFIX = {PROBE_PREFIX:?}\n{PROBE}");
        let mut command = match self {
            Blender::PythonModule { python } => {
                let mut command = Command::new(python);
                command.env("PYTHONNOUSERSITE", "1").args(["-c", &code]);
                command
            }
            Blender::Executable { path } => {
                let mut command = Command::new(path);
                command.args(["-b", "--factory-startup", "--python-exit-code", "1", "--python-expr", &code]);
                command
            }
        };
        let program = self.program().to_path_buf();
        let output =
            command.stdin(Stdio::null()).output().map_err(|source| ProvisionError::Io { what: "cannot run", path: program.clone(), source })?;
        let stdout = String::from_utf8_lossy(&output.stdout);
        let parsed = stdout.lines().find_map(|line| line.strip_prefix(PROBE_PREFIX)).and_then(|json| serde_json::from_str::<BlenderInfo>(json).ok());
        match parsed {
            Some(info) if output.status.success() => Ok(info),
            _ => Err(ProvisionError::Probe {
                program,
                status: output.status.to_string(),
                stderr: tail(&String::from_utf8_lossy(&output.stderr), 2000),
            }),
        }
    }
}

/// Marks the probe's line among Blender's own output.
const PROBE_PREFIX: &str = "synthgen-probe:";
/// Prints a [`BlenderInfo`] as JSON after `PREFIX` (set to [`PROBE_PREFIX`] before it runs).
/// bpy reports no OpenImageDenoise version, so it is read
/// from the name of the library the build ships in its `lib` folder, two levels above the
/// data files in a Blender download and in the bpy wheel alike, e.g.
/// `libOpenImageDenoise_core.so.2.3.3` (`None` where the name carries none, as on Windows).
const PROBE: &str = r#"
import bpy, json, os, re
datafiles = bpy.utils.system_resource('DATAFILES')
lib = os.path.join(datafiles, os.pardir, os.pardir, 'lib')
found = [re.search(r'OpenImageDenoise_core\D*?(\d+\.\d+\.\d+)', name) for name in (os.listdir(lib) if os.path.isdir(lib) else [])]
print(PREFIX + json.dumps({
    'version': bpy.app.version_string,
    'build_hash': bpy.app.build_hash.decode(),
    'datafiles': datafiles,
    'oidn_version': max((m.group(1) for m in found if m), default=None),
}))
"#;

/// What a Blender says about itself.
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize)]
pub struct BlenderInfo {
    /// `bpy.app.version_string`, e.g. `4.5.17 LTS`.
    pub version: String,
    /// `bpy.app.build_hash`, the commit it was built from.
    pub build_hash: String,
    /// Blender's `datafiles` folder.
    pub datafiles: PathBuf,
    /// The version of the OpenImageDenoise it ships, where its library could be found.
    pub oidn_version: Option<String>,
}

impl BlenderInfo {
    /// What `dataset.json` records of this Blender rendering with `settings`.
    pub fn renderer(&self, settings: &RenderSettings) -> RendererInfo {
        let denoiser = match &self.oidn_version {
            Some(version) => format!("OpenImageDenoise {version}"),
            None => "OpenImageDenoise".to_owned(),
        };
        RendererInfo {
            blender_version: self.version.clone(),
            blender_build_hash: self.build_hash.clone(),
            denoiser: settings.denoise.then_some(denoiser),
        }
    }

    /// The CC0 HDRIs Blender ships (Poly Haven originals, 1K): `city`, `courtyard`, `forest`,
    /// `interior`, `night`, `studio`, `sunrise`, `sunset`, as `.exr` files, sorted by name.
    pub fn studio_hdris(&self) -> Result<Vec<PathBuf>, ProvisionError> {
        let dir = self.datafiles.join("studiolights").join("world");
        let entries = fs::read_dir(&dir).map_err(io_error("cannot list Blender's HDRIs in", &dir))?;
        let mut hdris = Vec::new();
        for entry in entries {
            let path = entry.map_err(io_error("cannot list Blender's HDRIs in", &dir))?.path();
            if path.extension().is_some_and(|e| e == "exr") {
                hdris.push(path);
            }
        }
        hdris.sort();
        Ok(hdris)
    }
}

/// Why Blender could not be found or installed.
#[derive(Debug, thiserror::Error)]
pub enum ProvisionError {
    /// The path given with `--blender` or `SYNTHGEN_BLENDER` does not exist.
    #[error("the Blender named by --blender or SYNTHGEN_BLENDER, {}, does not exist", path.display())]
    ExplicitMissing {
        /// The path as given.
        path: PathBuf,
    },
    /// Blender has to be installed, but none of [`Provisioner::python_candidates`] is CPython
    /// 3.11, which the `bpy` wheels need.
    #[error(
        "Blender is not installed and cannot be installed: no CPython {PYTHON_VERSION} was found \
         (tried {tried}). Install CPython {PYTHON_VERSION} with its venv module (Debian/Ubuntu: \
         `apt-get install python3.11 python3.11-venv`; macOS: `brew install python@3.11`; or \
         `pyenv install 3.11`) and run again, or pass --blender PATH (or set SYNTHGEN_BLENDER) to a \
         Blender {BLENDER_SERIES} executable"
    )]
    NoPython {
        /// The candidates tried, comma-separated (`nothing` when there were none).
        tried: String,
    },
    /// `python -m venv` could not create the environment, usually for want of the venv module.
    #[error(
        "`{python} -m venv {}` failed ({status}); install Python's venv module \
         (Debian/Ubuntu: `apt-get install python3.11-venv`) and run again; output in {}",
        venv.display(), log.display()
    )]
    Venv {
        /// The interpreter that ran it, as named among the candidates.
        python: String,
        /// The scratch folder the environment was created in, `bpy-venv.installing-PID`.
        venv: PathBuf,
        /// Its exit status, as text.
        status: String,
        /// The install log, `<cache>/bpy-install.log`, with the command's output.
        log: PathBuf,
    },
    /// `pip install` of [`BPY_REQUIREMENT`] failed in the new environment, usually for want of
    /// network access or disk space.
    #[error(
        "`pip install {BPY_REQUIREMENT}` into {} failed ({status}); it needs network access to PyPI \
         (about 370 MB) and 1 GB of disk. Output in {}. Alternatively pass --blender PATH (or set \
         SYNTHGEN_BLENDER) to a Blender {BLENDER_SERIES} executable",
        venv.display(), log.display()
    )]
    Pip {
        /// The scratch folder of the environment, `bpy-venv.installing-PID`.
        venv: PathBuf,
        /// Its exit status, as text.
        status: String,
        /// The install log, `<cache>/bpy-install.log`, with the command's output.
        log: PathBuf,
    },
    /// `import bpy` failed in the environment that pip has just installed into.
    #[error("`import bpy` fails in the freshly installed {} ({status}); output in {}", venv.display(), log.display())]
    Import {
        /// The scratch folder of the environment, `bpy-venv.installing-PID`.
        venv: PathBuf,
        /// Its exit status, as text.
        status: String,
        /// The install log, `<cache>/bpy-install.log`, with the command's output.
        log: PathBuf,
    },
    /// [`Blender::probe`] found no line of JSON in the program's output, or the program
    /// exited with an error.
    #[error("`{}` did not report its Blender version ({status}); its error output ends with:\n{stderr}", program.display())]
    Probe {
        /// The program that was run ([`Blender::program`]).
        program: PathBuf,
        /// Its exit status, as text.
        status: String,
        /// The last 2000 characters of its error output.
        stderr: String,
    },
    /// The user's cache directory is unknown, so there is nowhere to install Blender.
    #[error("no cache directory: neither XDG_CACHE_HOME nor HOME is set; set one of them or pass --blender")]
    NoCacheDir,
    /// A file or folder in the cache could not be read, written or moved, or a program could
    /// not be started.
    #[error("{what} {}", path.display())]
    Io {
        /// What failed, e.g. `cannot write`; the message puts it before the path.
        what: &'static str,
        /// The file or folder concerned (the program, or the install log when an installer
        /// step could not be started).
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
}

fn io_error<'a>(what: &'static str, path: &'a Path) -> impl FnOnce(io::Error) -> ProvisionError + 'a {
    move |source| ProvisionError::Io { what, path: path.to_path_buf(), source }
}

/// Finds or installs Blender. Fields are public so that callers (and tests) can point it
/// elsewhere; [`Provisioner::new`] gives the defaults.
#[derive(Debug, Clone)]
pub struct Provisioner {
    /// From `--blender` or `SYNTHGEN_BLENDER`.
    pub explicit: Option<PathBuf>,
    /// Holds `bpy-venv/`, its install log and the extracted worker script.
    pub cache_dir: PathBuf,
    /// Interpreters tried, in order, to create the environment; the first that reports
    /// version 3.11 is used.
    pub python_candidates: Vec<OsString>,
}

impl Provisioner {
    /// `explicit` as given, the user's cache directory (`$XDG_CACHE_HOME/synthgen`, else
    /// `~/.cache/synthgen` on Linux), and `python3.11`, `python3`, `python` as interpreters.
    pub fn new(explicit: Option<PathBuf>) -> Result<Provisioner, ProvisionError> {
        let cache_dir = dirs::cache_dir().ok_or(ProvisionError::NoCacheDir)?.join("synthgen");
        let python_candidates = ["python3.11", "python3", "python"].map(OsString::from).to_vec();
        Ok(Provisioner { explicit, cache_dir, python_candidates })
    }

    /// The virtual environment synthgen installs `bpy` into.
    pub fn venv_dir(&self) -> PathBuf {
        self.cache_dir.join("bpy-venv")
    }

    /// Resolves Blender as the module docs describe; `say` receives one line per step of an
    /// installation (nothing is said when Blender is already there).
    pub fn provide(&self, say: &mut dyn FnMut(&str)) -> Result<Blender, ProvisionError> {
        if let Some(path) = &self.explicit {
            if !path.exists() {
                return Err(ProvisionError::ExplicitMissing { path: path.clone() });
            }
            let is_python = path.file_name().is_some_and(|n| n.to_string_lossy().starts_with("python"));
            return Ok(if is_python { Blender::PythonModule { python: path.clone() } } else { Blender::Executable { path: path.clone() } });
        }
        let venv = self.venv_dir();
        if venv.join(READY_MARKER).exists() {
            return Ok(Blender::PythonModule { python: venv_python(&venv) });
        }
        self.install(say)
    }

    /// Creates the environment in a scratch folder and renames it into place when `import
    /// bpy` works, so an interrupted install leaves nothing that looks finished and two
    /// processes installing at once do not share a half-written folder.
    fn install(&self, say: &mut dyn FnMut(&str)) -> Result<Blender, ProvisionError> {
        let (python, tried) = self.find_python();
        let python = python.ok_or(ProvisionError::NoPython { tried })?;
        fs::create_dir_all(&self.cache_dir).map_err(io_error("cannot create cache directory", &self.cache_dir))?;
        let venv = self.venv_dir();
        let scratch = self.cache_dir.join(format!("bpy-venv.installing-{}", std::process::id()));
        let log = self.cache_dir.join("bpy-install.log");
        let python_name = python.to_string_lossy().into_owned();
        say(&format!(
            "Blender not found: installing {BPY_REQUIREMENT} (Blender as a Python module) into {} \
             with {python_name}; about 370 MB to download, once",
            venv.display()
        ));
        if scratch.exists() {
            fs::remove_dir_all(&scratch).map_err(io_error("cannot remove", &scratch))?;
        }
        let status = run_logged(Command::new(&python).arg("-m").arg("venv").arg(&scratch), &log)?;
        if !status.success() {
            return Err(ProvisionError::Venv { python: python_name, venv: scratch, status: status.to_string(), log });
        }
        let scratch_python = venv_python(&scratch);
        say(&format!("running pip install {BPY_REQUIREMENT} (log: {})", log.display()));
        let status = run_logged(
            Command::new(&scratch_python).args(["-m", "pip", "install", "--disable-pip-version-check", "--no-input"]).arg(BPY_REQUIREMENT),
            &log,
        )?;
        if !status.success() {
            return Err(ProvisionError::Pip { venv: scratch, status: status.to_string(), log });
        }
        let status = run_logged(Command::new(&scratch_python).args(["-c", "import bpy; print('bpy', bpy.app.version_string)"]), &log)?;
        if !status.success() {
            return Err(ProvisionError::Import { venv: scratch, status: status.to_string(), log });
        }
        fs::write(scratch.join(READY_MARKER), BPY_REQUIREMENT).map_err(io_error("cannot write", &scratch))?;
        match fs::rename(&scratch, &venv) {
            Ok(()) => {}
            // Another process finished first: use its environment, drop ours.
            Err(_) if venv.join(READY_MARKER).exists() => {
                fs::remove_dir_all(&scratch).map_err(io_error("cannot remove", &scratch))?;
            }
            Err(source) => return Err(ProvisionError::Io { what: "cannot move into place", path: venv, source }),
        }
        say(&format!("installed {BPY_REQUIREMENT} into {}", venv.display()));
        Ok(Blender::PythonModule { python: venv_python(&venv) })
    }

    /// The first candidate interpreter that is CPython 3.11, and the list of what was tried.
    fn find_python(&self) -> (Option<OsString>, String) {
        let check = format!("import sys; sys.exit(0 if sys.version_info[:2] == ({}) else 1)", PYTHON_VERSION.replace('.', ", "));
        let found = self.python_candidates.iter().find(|candidate| {
            Command::new(candidate)
                .args(["-c", &check])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success())
        });
        let tried: Vec<String> = self.python_candidates.iter().map(|c| c.to_string_lossy().into_owned()).collect();
        let tried = if tried.is_empty() { "nothing".to_owned() } else { tried.join(", ") };
        (found.cloned(), tried)
    }

    /// Writes the embedded worker script into the cache (unless it is there already) and
    /// returns its path. The file is named by the script's hash: two synthgen versions
    /// rendering from one cache (a node's home directory, a shared one on a farm) each keep
    /// their own, where one name would let a worker that one version starts run the script
    /// the other wrote last.
    pub fn worker_script(&self) -> Result<PathBuf, ProvisionError> {
        let dir = self.cache_dir.join("blender_scripts");
        let hash: String = Sha256::digest(WORKER_SCRIPT).iter().take(8).map(|b| format!("{b:02x}")).collect();
        let path = dir.join(format!("worker-{hash}.py"));
        if fs::read_to_string(&path).is_ok_and(|s| s == WORKER_SCRIPT) {
            return Ok(path);
        }
        fs::create_dir_all(&dir).map_err(io_error("cannot create", &dir))?;
        // Write beside it and rename, so a worker never starts from a half-written script.
        let scratch = dir.join(format!("worker-{hash}.py.{}", std::process::id()));
        fs::write(&scratch, WORKER_SCRIPT).map_err(io_error("cannot write", &scratch))?;
        fs::rename(&scratch, &path).map_err(io_error("cannot write", &path))?;
        Ok(path)
    }
}

/// The last `max` characters of `text`.
fn tail(text: &str, max: usize) -> String {
    let skip = text.chars().count().saturating_sub(max);
    text.chars().skip(skip).collect()
}

/// The interpreter inside a virtual environment.
fn venv_python(venv: &Path) -> PathBuf {
    if cfg!(windows) {
        venv.join("Scripts").join("python.exe")
    } else {
        venv.join("bin").join("python")
    }
}

/// Runs a command with its output appended to `log`.
fn run_logged(command: &mut Command, log: &Path) -> Result<std::process::ExitStatus, ProvisionError> {
    let file = fs::OpenOptions::new().create(true).append(true).open(log).map_err(io_error("cannot open", log))?;
    let err = file.try_clone().map_err(io_error("cannot open", log))?;
    command.stdin(Stdio::null()).stdout(file).stderr(err).status().map_err(|source| ProvisionError::Io {
        what: "cannot run the installer; its log is",
        path: log.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_python_311_the_error_says_what_to_install() {
        let cache = tempfile::tempdir().unwrap();
        let provisioner =
            Provisioner { explicit: None, cache_dir: cache.path().to_path_buf(), python_candidates: vec!["synthgen-no-such-python".into()] };
        let error = provisioner.provide(&mut |_| {}).unwrap_err();
        let message = error.to_string();
        assert!(matches!(error, ProvisionError::NoPython { .. }), "{message}");
        assert!(message.contains("synthgen-no-such-python"), "{message}");
        assert!(message.contains("apt-get install python3.11 python3.11-venv"), "{message}");
        assert!(message.contains("--blender"), "{message}");
        assert!(!provisioner.venv_dir().exists());
    }

    #[test]
    fn an_explicit_path_is_used_as_named() {
        let dir = tempfile::tempdir().unwrap();
        let python = dir.path().join("python3.11");
        let blender = dir.path().join("blender");
        fs::write(&python, "").unwrap();
        fs::write(&blender, "").unwrap();
        let provide = |path: &Path| {
            Provisioner { explicit: Some(path.to_path_buf()), cache_dir: dir.path().join("cache"), python_candidates: vec![] }
                .provide(&mut |_| panic!("nothing to install"))
        };
        assert_eq!(provide(&python).unwrap(), Blender::PythonModule { python: python.clone() });
        assert_eq!(provide(&blender).unwrap(), Blender::Executable { path: blender.clone() });
        let missing = dir.path().join("nope");
        assert!(matches!(provide(&missing), Err(ProvisionError::ExplicitMissing { .. })));
    }

    #[test]
    fn the_worker_script_is_extracted_once_and_kept_current() {
        let dir = tempfile::tempdir().unwrap();
        let provisioner = Provisioner { explicit: None, cache_dir: dir.path().to_path_buf(), python_candidates: vec![] };
        let path = provisioner.worker_script().unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), WORKER_SCRIPT);
        fs::write(&path, "damaged").unwrap();
        assert_eq!(provisioner.worker_script().unwrap(), path);
        assert_eq!(fs::read_to_string(&path).unwrap(), WORKER_SCRIPT);
    }

    #[test]
    fn another_versions_worker_script_is_left_alone() {
        // Another synthgen version extracted its script into the same cache, and may be
        // rendering with it.
        let dir = tempfile::tempdir().unwrap();
        let scripts = dir.path().join("blender_scripts");
        fs::create_dir_all(&scripts).unwrap();
        let theirs = scripts.join("worker-0123456789abcdef.py");
        fs::write(&theirs, "# protocol of another version").unwrap();
        let provisioner = Provisioner { explicit: None, cache_dir: dir.path().to_path_buf(), python_candidates: vec![] };
        let ours = provisioner.worker_script().unwrap();
        assert_ne!(ours, theirs);
        assert_eq!(fs::read_to_string(&ours).unwrap(), WORKER_SCRIPT);
        assert_eq!(fs::read_to_string(&theirs).unwrap(), "# protocol of another version");
    }
}
