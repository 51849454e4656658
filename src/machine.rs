//! What a run was made on: the CPU and the SIMD features that burn's CPU kernels choose
//! between at run time.
//!
//! A closed-loop run repeats episode for episode on one machine, but not on another: the
//! kernels' rounding differs with the instruction set, and the loop amplifies the
//! difference into other episodes (`docs/results.md`, "the same checkpoint on another
//! machine": 8 points of SR on the same weights). So every `navigate` run writes
//! [`MACHINE_FILE`] beside its episodes, and `compare` refuses to pair runs made on
//! different machines unless told to.
//!
//! ```
//! use roamflow::machine::MachineInfo;
//!
//! let here = MachineInfo::current();
//! let dir = std::env::temp_dir().join(format!("roamflow-machine-doc-{}", std::process::id()));
//! here.write(&dir)?;
//! assert_eq!(MachineInfo::read(&dir)?, Some(here.clone()));
//! assert!(here.same_kernels(&MachineInfo::current()));
//! # std::fs::remove_dir_all(&dir).ok();
//! # Ok::<(), roamflow::error::Error>(())
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The file a run's folder keeps its [`MachineInfo`] in.
pub const MACHINE_FILE: &str = "machine.json";

/// The machine a run was made on, as far as its floating-point results depend on it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MachineInfo {
    /// The target architecture (`x86_64`, `aarch64`, ...).
    pub arch: String,
    /// The CPU's model name (`/proc/cpuinfo` on Linux; `unknown` elsewhere).
    pub cpu: String,
    /// The SIMD features detected at run time among those the kernels dispatch on.
    pub simd: Vec<String>,
    /// Worker threads of the run (recorded, not compared: the Stage II rollouts are tested
    /// to give the same results on one and two threads).
    pub threads: usize,
}

impl MachineInfo {
    /// This machine.
    pub fn current() -> Self {
        Self {
            arch: std::env::consts::ARCH.to_string(),
            cpu: cpu_model().unwrap_or_else(|| "unknown".to_string()),
            simd: simd_features(),
            threads: rayon::current_num_threads(),
        }
    }

    /// Whether runs made on `self` and on `other` run the same kernels with the same
    /// rounding: the same architecture, CPU model and SIMD features.
    pub fn same_kernels(&self, other: &Self) -> bool {
        self.arch == other.arch && self.cpu == other.cpu && self.simd == other.simd
    }

    /// One line for messages: `AMD EPYC (x86_64: avx, avx2, fma)`.
    pub fn describe(&self) -> String {
        let simd = if self.simd.is_empty() {
            "no SIMD features recorded".to_string()
        } else {
            self.simd.join(", ")
        };
        format!("{} ({}: {simd})", self.cpu, self.arch)
    }

    /// Writes [`MACHINE_FILE`] into `folder` (created if needed).
    pub fn write(&self, folder: &Path) -> Result<()> {
        let path = folder.join(MACHINE_FILE);
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::config("machine", e.to_string()))?;
        crate::atomic::write_atomic(&path, text.as_bytes()).map_err(|(p, e)| Error::io(&p, e))
    }

    /// Reads `folder`'s [`MACHINE_FILE`]: `None` where there is none (runs made before it
    /// was recorded), an error where it does not parse.
    pub fn read(folder: &Path) -> Result<Option<Self>> {
        let path = folder.join(MACHINE_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(Error::io(&path, e)),
        };
        serde_json::from_str(&text).map(Some).map_err(|e| {
            Error::io(
                &path,
                std::io::Error::new(std::io::ErrorKind::InvalidData, e),
            )
        })
    }
}

/// Two runs made on machines whose kernels round differently (see
/// [`MachineInfo::same_kernels`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MachineMismatch {
    /// The first folder with a [`MACHINE_FILE`], and its machine.
    pub first: (PathBuf, MachineInfo),
    /// The first folder after it made on another machine, and that machine.
    pub other: (PathBuf, MachineInfo),
}

impl std::fmt::Display for MachineMismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "`{}` was made on {} but `{}` on {}",
            self.first.0.display(),
            self.first.1.describe(),
            self.other.0.display(),
            self.other.1.describe()
        )
    }
}

/// The first pair of `folders` made on different machines, by their [`MACHINE_FILE`]s;
/// folders without one are skipped, and a file that does not parse is an error.
pub fn mismatched_machines<P: AsRef<Path>>(folders: &[P]) -> Result<Option<MachineMismatch>> {
    let mut first: Option<(PathBuf, MachineInfo)> = None;
    for dir in folders {
        let dir = dir.as_ref();
        let Some(machine) = MachineInfo::read(dir)? else {
            continue;
        };
        match &first {
            None => first = Some((dir.to_path_buf(), machine)),
            Some(reference) if !reference.1.same_kernels(&machine) => {
                return Ok(Some(MachineMismatch {
                    first: reference.clone(),
                    other: (dir.to_path_buf(), machine),
                }));
            }
            Some(_) => {}
        }
    }
    Ok(None)
}

/// A training run resumed on another machine than the one it began on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ResumedElsewhere {
    /// The machine the run began on (its [`MACHINE_FILE`]).
    pub began: MachineInfo,
    /// This machine.
    pub here: MachineInfo,
}

impl std::fmt::Display for ResumedElsewhere {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "this run began on {} and goes on here on {}: it continues correctly but no \
             longer repeats the uninterrupted run step for step",
            self.began.describe(),
            self.here.describe()
        )
    }
}

/// For a training run's `folder`: writes this machine into its [`MACHINE_FILE`] when the
/// run begins there; when it is resumed on another machine than the one it began on, says
/// so (the file keeps the first). Such a run goes on correctly but no longer repeats the
/// uninterrupted run. A run begun before the file existed records the machine it is first
/// resumed on.
pub fn record_run_machine(folder: &Path) -> Result<Option<ResumedElsewhere>> {
    let here = MachineInfo::current();
    match MachineInfo::read(folder)? {
        None => here.write(folder).map(|()| None),
        Some(began) if began.same_kernels(&here) => Ok(None),
        Some(began) => Ok(Some(ResumedElsewhere { began, here })),
    }
}

fn cpu_model() -> Option<String> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    info.lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, name)| name.trim().to_string())
        .filter(|name| !name.is_empty())
}

#[cfg(target_arch = "x86_64")]
fn simd_features() -> Vec<String> {
    let mut found = Vec::new();
    macro_rules! probe {
        ($($feature:tt),*) => {
            $(if std::arch::is_x86_feature_detected!($feature) {
                found.push($feature.to_string());
            })*
        };
    }
    probe!(
        "sse4.1", "sse4.2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512bw", "avx512dq",
        "avx512vl"
    );
    found
}

#[cfg(target_arch = "aarch64")]
fn simd_features() -> Vec<String> {
    let mut found = Vec::new();
    if std::arch::is_aarch64_feature_detected!("neon") {
        found.push("neon".to_string());
    }
    if std::arch::is_aarch64_feature_detected!("fp16") {
        found.push("fp16".to_string());
    }
    found
}

#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
fn simd_features() -> Vec<String> {
    Vec::new()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn another_instruction_set_is_another_machine_but_the_thread_count_is_not() {
        let here = MachineInfo {
            arch: "x86_64".into(),
            cpu: "AMD EPYC".into(),
            simd: vec!["avx".into(), "avx2".into(), "fma".into()],
            threads: 2,
        };
        let more_threads = MachineInfo {
            threads: 16,
            ..here.clone()
        };
        assert!(here.same_kernels(&more_threads));
        let with_avx512 = MachineInfo {
            simd: vec!["avx".into(), "avx2".into(), "fma".into(), "avx512f".into()],
            ..here.clone()
        };
        assert!(!here.same_kernels(&with_avx512));
        let other_cpu = MachineInfo {
            cpu: "Intel Xeon".into(),
            ..here.clone()
        };
        assert!(!here.same_kernels(&other_cpu));
        assert_eq!(here.describe(), "AMD EPYC (x86_64: avx, avx2, fma)");
    }

    #[test]
    fn a_folder_without_the_file_reads_as_none_and_a_corrupt_file_is_an_error() {
        let dir = std::env::temp_dir().join(format!("roamflow-machine-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(MachineInfo::read(&dir).unwrap(), None);
        let here = MachineInfo::current();
        here.write(&dir).unwrap();
        assert_eq!(MachineInfo::read(&dir).unwrap(), Some(here.clone()));

        // Folders made on one machine, one without the file, then one made elsewhere.
        let (same, bare, other) = (dir.join("same"), dir.join("bare"), dir.join("other"));
        std::fs::create_dir_all(&bare).unwrap();
        here.write(&same).unwrap();
        let elsewhere = MachineInfo {
            cpu: format!("{} (another)", here.cpu),
            ..here.clone()
        };
        elsewhere.write(&other).unwrap();
        assert_eq!(mismatched_machines(&[&dir, &bare, &same]).unwrap(), None);
        let mismatch = mismatched_machines(&[&bare, &dir, &same, &other])
            .unwrap()
            .expect("another CPU");
        assert_eq!(mismatch.first, (dir.clone(), here.clone()));
        assert_eq!(mismatch.other, (other.clone(), elsewhere.clone()));
        assert!(mismatch.to_string().contains("(another)"), "{mismatch}");

        // A training run: recorded where it begins, silent when resumed on the same
        // machine, and the first machine named when resumed on another.
        let run = dir.join("run");
        assert_eq!(record_run_machine(&run).unwrap(), None);
        assert_eq!(MachineInfo::read(&run).unwrap(), Some(here.clone()));
        assert_eq!(record_run_machine(&run).unwrap(), None);
        elsewhere.write(&run).unwrap();
        let resumed = record_run_machine(&run).unwrap().expect("began elsewhere");
        assert_eq!(resumed.began, elsewhere);
        assert!(resumed.to_string().contains("(another)"), "{resumed}");
        assert_eq!(MachineInfo::read(&run).unwrap(), Some(elsewhere));

        std::fs::write(dir.join(MACHINE_FILE), "{ not json").unwrap();
        let err = MachineInfo::read(&dir).unwrap_err().to_string();
        assert!(err.contains(MACHINE_FILE), "{err}");
        assert!(mismatched_machines(&[&bare, &dir]).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
