//! One way to write a file so that an interrupted write leaves no half file: the bytes go
//! to `<name>.partial` beside it, are synced to disk, and the temporary file is renamed
//! over the target (a rename within one directory is atomic on the platforms we run on),
//! and the folder is synced so that the rename itself is on disk.
//! Every writer of checkpoints, configuration files and dataset metadata goes through it.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The I/O error of an atomic write and the path it concerns.
pub type AtomicWriteError = (PathBuf, std::io::Error);

/// Writes `bytes` to `path` atomically (see the module docs), creating missing parent
/// folders. On error the previous file at `path`, if any, is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), AtomicWriteError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| (parent.to_path_buf(), e))?;
    }
    let tmp = partial_path(path);
    let result = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err((tmp, e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        (path.to_path_buf(), e)
    })?;
    // The rename is an entry of the parent folder: sync it too, or a crash may lose it.
    sync_parent(path)
}

/// Syncs the folder that holds `path` ([`sync_dir`]), after a rename or a removal there.
pub fn sync_parent(path: &Path) -> Result<(), AtomicWriteError> {
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    sync_dir(parent).map_err(|e| (parent.to_path_buf(), e))
}

/// Syncs the folder `dir` itself to disk, so that files created, renamed or removed in it
/// survive a crash (`fsync` of the directory on Unix). Elsewhere, and on file systems that
/// cannot sync a folder, there is nothing to do and it returns `Ok`.
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        match std::fs::File::open(dir)?.sync_all() {
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::InvalidInput | std::io::ErrorKind::Unsupported
                ) =>
            {
                Ok(())
            }
            other => other,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        Ok(())
    }
}

/// `<path>.partial`: the name appends, so `a.json` and `a.toml` never share one.
fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".partial");
    PathBuf::from(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("roamflow-atomic-{}", std::process::id()));
        let path = dir.join("nested").join("a.json");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        assert!(!partial_path(&path).exists());
        // A target that cannot be written (a folder stands there) keeps what was there.
        let blocked = dir.join("blocked");
        std::fs::create_dir_all(blocked.join("inner")).unwrap();
        assert!(write_atomic(&blocked, b"x").is_err());
        assert!(blocked.join("inner").is_dir());
        assert!(!partial_path(&blocked).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_folder_syncs_and_a_missing_one_is_an_error() {
        let dir = std::env::temp_dir().join(format!("roamflow-sync-dir-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        sync_dir(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        #[cfg(unix)]
        assert_eq!(
            sync_dir(&dir).unwrap_err().kind(),
            std::io::ErrorKind::NotFound
        );
    }
}
