//! Outputs written whole or not at all, so that nothing a user has is lost to an interrupted
//! or a failed run:
//! - [`write_atomically`]: one file, through a temporary file beside it and a rename;
//! - [`StagedOutput`]: one output folder, staged beside it and swapped in whole, under a lock.
//!
//! And inputs read only where they are regular files ([`read_regular`], [`require_regular`]):
//! a FIFO blocks its reader forever and a device such as `/dev/zero` never ends, so what is
//! not a regular file is refused before it is opened.
#![deny(missing_docs)]

pub mod report;
mod staged;

use std::io::Write;
use std::path::{Path, PathBuf};

pub use staged::{refuse_replacing_inputs, refuse_writing_inside, StagedOutput};

/// A write that failed: the path it failed on (the folder, the temporary file or the target)
/// and why.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct WriteError {
    /// The path the failing call was given.
    pub path: PathBuf,
    /// The operating system's error.
    #[source]
    pub source: std::io::Error,
}

/// `path` (its link followed) is a regular file, or an error saying what it is instead.
pub fn require_regular(path: &Path) -> std::io::Result<()> {
    regular_size(path).map(|_| ())
}

/// The size of the regular file `path` (its link followed), or an error saying what it is
/// instead.
fn regular_size(path: &Path) -> std::io::Result<u64> {
    use std::os::unix::fs::FileTypeExt;
    let metadata = std::fs::metadata(path)?;
    let kind = metadata.file_type();
    let what = match () {
        _ if kind.is_file() => return Ok(metadata.len()),
        _ if kind.is_dir() => "a folder",
        _ if kind.is_fifo() => "a FIFO",
        _ if kind.is_socket() => "a socket",
        _ if kind.is_char_device() || kind.is_block_device() => "a device",
        _ => "not a file",
    };
    Err(std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!("{what}, not a regular file: refused before it is opened"),
    ))
}

/// The bytes of the regular file `path` ([`require_regular`] first).
pub fn read_regular(path: &Path) -> std::io::Result<Vec<u8>> {
    require_regular(path)?;
    std::fs::read(path)
}

/// The bytes of the regular file `path` ([`require_regular`] first), refused unread where it
/// holds more than `most_bytes`: what a format can hold bounds what is read.
pub fn read_regular_at_most(path: &Path, most_bytes: u64) -> std::io::Result<Vec<u8>> {
    let size = regular_size(path)?;
    if size > most_bytes {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "{size} bytes, more than the {most_bytes} such a file can hold: refused unread"
            ),
        ));
    }
    use std::io::Read;
    let mut bytes = Vec::with_capacity(size as usize);
    std::fs::File::open(path)?
        .take(most_bytes + 1)
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > most_bytes {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("grew past the {most_bytes} bytes such a file can hold while it was read"),
        ));
    }
    Ok(bytes)
}

/// The text of the regular file `path` ([`require_regular`] first).
pub fn read_regular_to_string(path: &Path) -> std::io::Result<String> {
    require_regular(path)?;
    std::fs::read_to_string(path)
}

/// The CRC-32 of the regular file `path` ([`require_regular`] first), read through a megabyte
/// at a time: a file may be larger than memory.
pub fn crc32_of_regular(path: &Path) -> std::io::Result<u32> {
    use std::io::Read;
    require_regular(path)?;
    let mut file = std::fs::File::open(path)?;
    let mut hasher = crc32fast::Hasher::new();
    let mut buffer = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut buffer)?;
        if n == 0 {
            return Ok(hasher.finalize());
        }
        hasher.update(&buffer[..n]);
    }
}

/// Write `contents` to `path` atomically: a temporary file in the same folder, then a rename,
/// so a reader never sees a half-written file and an interrupted write loses nothing.
pub fn write_atomically(path: &Path, contents: &[u8]) -> Result<(), WriteError> {
    let failed = |at: &Path| {
        let at = at.to_path_buf();
        move |source| WriteError { path: at, source }
    };
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(failed(dir))?;
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{file_name}.tmp{}", std::process::id()));
    let mut file = std::fs::File::create(&tmp).map_err(failed(&tmp))?;
    file.write_all(contents)
        .and_then(|_| file.sync_all())
        .map_err(failed(&tmp))?;
    std::fs::rename(&tmp, path).map_err(failed(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn special_files_are_refused_before_they_are_opened() {
        let dir = tempfile::tempdir().expect("dir");
        let fifo = dir.path().join("frame.png");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        assert!(made.is_ok_and(|s| s.success()), "mkfifo");
        // Opening the FIFO for reading would block this test forever.
        let err = read_regular(&fifo).expect_err("a FIFO");
        assert!(
            err.to_string().contains("a FIFO, not a regular file"),
            "{err}"
        );
        let link = dir.path().join("zero.png");
        std::os::unix::fs::symlink("/dev/zero", &link).expect("link");
        let err = read_regular_to_string(&link).expect_err("a device");
        assert!(err.to_string().contains("a device"), "{err}");
        assert!(read_regular(dir.path())
            .expect_err("a folder")
            .to_string()
            .contains("a folder"));
        let file = dir.path().join("data.csv");
        std::fs::write(&file, "1,2\n").expect("write");
        assert_eq!(read_regular_to_string(&file).expect("a file"), "1,2\n");
    }

    #[test]
    fn a_file_is_replaced_whole_and_leaves_no_temporary_behind() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("deep/nav.csv");
        write_atomically(&path, b"old").expect("first write");
        write_atomically(&path, b"new").expect("second write");
        assert_eq!(std::fs::read(&path).expect("read"), b"new");
        let names: Vec<_> = std::fs::read_dir(dir.path().join("deep"))
            .expect("list")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(names, ["nav.csv"]);
    }

    #[test]
    fn a_failed_write_names_the_path_it_failed_on() {
        let dir = tempfile::tempdir().expect("dir");
        let blocker = dir.path().join("file");
        std::fs::write(&blocker, "a file, not a folder").expect("write");
        let err = write_atomically(&blocker.join("nav.csv"), b"x").expect_err("no folder");
        assert_eq!(err.path, blocker);
    }
}
