//! Output files that a reader never sees half-written: the text goes to a temporary file in the same folder,
//! which is then renamed over the target (`tempfile`'s persist), so a crash or a full disk leaves either the old
//! file or the new one, and no stray partial file.
//!
//! What the rename must not replace is written in place instead: an output that is a device, a pipe or a socket
//! (`/dev/null`, `/dev/stdout`, a FIFO a viewer reads) is opened and written, and a symbolic link is followed, so
//! the file it points to gets the new text and the link stays. A folder is refused.

use std::io::Write;
use std::path::{Path, PathBuf};

/// How an output path is written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OutputTarget {
    /// A regular file, or none yet: replaced atomically (this is the path the rename goes to, links followed).
    Replace(PathBuf),
    /// A device, pipe or socket: opened and written where it is.
    InPlace(PathBuf),
}

/// Where `path` really leads and how it is to be written.
///
/// # Errors
/// `path` is a folder, or a link that cannot be followed.
pub fn output_target(path: &Path) -> std::io::Result<OutputTarget> {
    let resolved = follow_links(path)?;
    match std::fs::metadata(&resolved) {
        Ok(meta) if meta.is_dir() => Err(std::io::Error::new(
            std::io::ErrorKind::IsADirectory,
            format!("{} is a folder, not a file", path.display()),
        )),
        Ok(meta) if !meta.is_file() => Ok(OutputTarget::InPlace(resolved)),
        _ => Ok(OutputTarget::Replace(resolved)),
    }
}

/// `path` with every symbolic link along its final component followed (a dangling link leads to where it points).
fn follow_links(path: &Path) -> std::io::Result<PathBuf> {
    let mut current = path.to_path_buf();
    // A loop of links is the operating system's error to report; 40 is Linux's own limit.
    for _ in 0..40 {
        match std::fs::symlink_metadata(&current) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let target = std::fs::read_link(&current)?;
                current = if target.is_absolute() {
                    target
                } else {
                    folder_of(&current).join(target)
                };
            }
            _ => return Ok(current),
        }
    }
    Err(std::io::Error::other(format!(
        "{}: too many levels of symbolic links",
        path.display()
    )))
}

/// `<path>.partial`, beside the final file (a rename within one directory is atomic).
pub fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".partial");
    PathBuf::from(name)
}

/// An output written as a stream (a joint file, a command log) that appears under its name only when complete:
/// it is written to [`partial_path`] of the target and renamed by [`PartialFile::finish`]; dropped unfinished, the
/// partial file is removed, so a run killed half-way never leaves a file that looks complete. A device or pipe is
/// written in place and never removed ([`output_target`]).
#[derive(Debug)]
pub struct PartialFile {
    /// Where the output ends up: the path with links followed.
    target: PathBuf,
    /// What is being written: the partial file, or the target itself when it is written in place.
    writing: PathBuf,
    finished: bool,
}

impl PartialFile {
    /// Opens the output for `path` and returns it with the file to write into.
    ///
    /// # Errors
    /// `path` is a folder, or the partial file or the device cannot be opened.
    pub fn create(path: &Path) -> std::io::Result<(Self, std::fs::File)> {
        let (target, writing, file) = match output_target(path)? {
            OutputTarget::Replace(target) => {
                let writing = partial_path(&target);
                let file = std::fs::File::create(&writing)?;
                (target, writing, file)
            }
            OutputTarget::InPlace(target) => {
                let file = std::fs::OpenOptions::new().write(true).open(&target)?;
                (target.clone(), target, file)
            }
        };
        let partial = PartialFile {
            target,
            writing,
            finished: false,
        };
        Ok((partial, file))
    }

    /// Puts the written file under its name (the caller has flushed it); a second call does nothing.
    ///
    /// # Errors
    /// The rename failed.
    pub fn finish(&mut self) -> std::io::Result<()> {
        if !self.finished && self.writing != self.target {
            std::fs::rename(&self.writing, &self.target)?;
        }
        self.finished = true;
        Ok(())
    }
}

impl Drop for PartialFile {
    fn drop(&mut self) {
        if !self.finished && self.writing != self.target {
            let _ = std::fs::remove_file(&self.writing);
        }
    }
}

/// Writes `bytes` to `path` atomically (or in place, see the module's note).
///
/// # Errors
/// The folder is missing or not writable, the disk is full, or `path` is a folder; nothing is left behind.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    match output_target(path)? {
        OutputTarget::InPlace(target) => {
            let mut file = std::fs::OpenOptions::new().write(true).open(target)?;
            file.write_all(bytes)?;
            file.flush()
        }
        OutputTarget::Replace(target) => {
            let mut temporary = temporary_in(folder_of(&target)).map_err(without_temporary)?;
            temporary.write_all(bytes)?;
            temporary.as_file().sync_all()?;
            temporary
                .persist(&target)
                .map_err(|e| without_temporary(e.error))?;
            Ok(())
        }
    }
}

/// A temporary file in `folder` that becomes an output: created with the permissions a plain `File::create` gives
/// (0o666 less the umask), not the owner-only 0o600 a temporary file gets by default, so a report or a log is as
/// readable as any file the user writes.
fn temporary_in(folder: &Path) -> std::io::Result<tempfile::NamedTempFile> {
    let mut builder = tempfile::Builder::new();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(folder)
}

/// Fails when [`write_atomically`] could not start writing `path` (its folder is missing or not writable, or it
/// is a folder), so that a command that computes for minutes finds out before it starts. Nothing is left behind;
/// a device or pipe is not opened (a pipe would wait for its reader).
///
/// # Errors
/// As [`write_atomically`] would fail to start.
pub fn check_writable(path: &Path) -> std::io::Result<()> {
    match output_target(path)? {
        OutputTarget::InPlace(_) => Ok(()),
        OutputTarget::Replace(target) => temporary_in(folder_of(&target))
            .map(drop)
            .map_err(without_temporary),
    }
}

/// The error without the name of the temporary file (`tempfile` appends `at path "…/.tmpXXXX"`), which the user
/// never asked for; the caller names the output.
fn without_temporary(error: std::io::Error) -> std::io::Error {
    let text = error.to_string();
    match text.split_once(" at path ") {
        Some((message, _)) => std::io::Error::new(error.kind(), message.to_string()),
        None => error,
    }
}

/// The folder a temporary file for `path` goes in: its parent, or the current folder for a bare file name.
fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    }
}

/// Whether two paths name the same file (after links), for refusing an output that would overwrite an input.
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        // Not both existing: compare what they would be created as.
        _ => match (follow_links(a), follow_links(b)) {
            (Ok(a), Ok(b)) => normalise(&a) == normalise(&b),
            _ => false,
        },
    }
}

/// `path` made absolute against the current folder, with `.` components dropped (no links resolved).
fn normalise(path: &Path) -> PathBuf {
    let absolute = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().unwrap_or_default().join(path)
    };
    absolute
        .components()
        .filter(|c| !matches!(c, std::path::Component::CurDir))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.json");
        write_atomically(&path, b"old").unwrap();
        write_atomically(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[cfg(unix)]
    #[test]
    fn an_output_gets_the_permissions_of_a_file_the_user_creates() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let written = dir.path().join("report.json");
        write_atomically(&written, b"{}").unwrap();
        let plain = dir.path().join("plain.json");
        std::fs::File::create(&plain).unwrap();
        let mode = |path: &Path| std::fs::metadata(path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&written), mode(&plain));
    }

    #[test]
    fn a_missing_folder_is_an_error_that_names_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let error = write_atomically(&dir.path().join("no/such/out.json"), b"x").unwrap_err();
        assert!(!error.to_string().contains(".tmp"), "{error}");
        assert!(check_writable(&dir.path().join("no/such/out.json")).is_err());
    }

    #[test]
    fn a_link_is_followed_a_device_written_in_place_and_a_folder_refused() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.json");
        let link = dir.path().join("link.json");
        std::fs::write(&real, b"old").unwrap();
        std::os::unix::fs::symlink("real.json", &link).unwrap();
        write_atomically(&link, b"new").unwrap();
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read(&real).unwrap(), b"new");

        let null = Path::new("/dev/null");
        write_atomically(null, b"gone").unwrap();
        check_writable(null).unwrap();
        let meta = std::fs::metadata(null).unwrap();
        assert!(!meta.is_file(), "/dev/null must stay a device");

        assert!(write_atomically(dir.path(), b"x").is_err());
        assert!(check_writable(dir.path()).is_err());
    }

    #[test]
    fn the_same_file_is_recognised_through_links_and_spellings() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("a.json");
        std::fs::write(&real, b"x").unwrap();
        let link = dir.path().join("b.json");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        assert!(same_file(&real, &link));
        assert!(same_file(&real, &dir.path().join(".").join("a.json")));
        assert!(same_file(
            &dir.path().join("new.json"),
            &dir.path().join("./new.json")
        ));
        assert!(!same_file(&real, &dir.path().join("new.json")));
    }
}
