//! Whole-file writes that never leave a partial file: the new content goes to `FILE.tmp`
//! beside it, is synced, and is renamed over `FILE` (then the folder is synced), so a crash
//! or a full disk leaves the previous file or the new one, whole; on any failure the
//! temporary file is removed (it would keep the space) and the error names the file and the
//! operation that failed. A path that exists and is not a regular file (a device such as
//! `/dev/null` or `/dev/stdout`, a named pipe) is written in place instead: renaming a file
//! over it would put a file where the device was (run as root, over `/dev/null` itself,
//! which every later `> /dev/null` then fills).

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Context, Result};

/// The temporary file of `path`: `FILE.tmp` in the same folder (a rename stays on one file
/// system).
pub fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `path` through `write`, which writes the whole content to the temporary path it
/// is given; then syncs, renames over `path` and syncs the folder. On failure the temporary
/// file is removed and `path` is left as it was.
pub fn write_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    write_through(path, &tmp_path(path), write)
}

/// The temporary file of the picture `path`: `NAME.tmp.EXT`, keeping the extension the
/// drawing library chooses the format by (`scope.png`: `scope.tmp.png`).
pub fn picture_tmp_path(path: &Path) -> PathBuf {
    match path.extension() {
        Some(ext) => {
            let mut e = std::ffi::OsString::from("tmp.");
            e.push(ext);
            path.with_extension(e)
        }
        None => tmp_path(path),
    }
}

/// Draws the picture `path` through `draw` (given the temporary path to draw into, as
/// [`write_with`]'s writer), so that a full disk never leaves a partial picture in place of a
/// good one; returns what `draw` returns.
pub fn write_picture<T>(path: &Path, draw: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    let mut value = None;
    write_through(path, &picture_tmp_path(path), |file| {
        value = Some(draw(file)?);
        Ok(())
    })?;
    value.with_context(|| format!("drawing {}", path.display()))
}

/// Whether `path` exists and is neither a regular file nor a folder: a device or a named
/// pipe, which is written in place (see the module's documentation).
fn is_special(path: &Path) -> bool {
    fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir())
}

/// [`write_with`] through the temporary file `tmp`.
fn write_through(path: &Path, tmp: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    if is_special(path) {
        return write(path);
    }
    let tmp = tmp.to_path_buf();
    let done = write(&tmp)
        .and_then(|()| {
            // On disk before the rename, so that not even a power loss leaves a torn file.
            File::open(&tmp)
                .and_then(|f| f.sync_all())
                .with_context(|| format!("syncing {}", tmp.display()))
        })
        .and_then(|()| {
            fs::rename(&tmp, path)
                .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
        });
    if done.is_err() {
        fs::remove_file(&tmp).ok();
    }
    done?;
    // The rename itself on disk.
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    File::open(dir)
        .and_then(|d| d.sync_all())
        .with_context(|| format!("syncing {}", dir.display()))
}

/// Writes `bytes` to `path` atomically ([`write_with`]).
pub fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |tmp| {
        File::create(tmp)
            .and_then(|mut f| f.write_all(bytes))
            .with_context(|| format!("writing {}", path.display()))
    })
}

/// Writes `value` as pretty JSON to `path` atomically.
pub fn write_json<T: serde::Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)
        .with_context(|| format!("serialising {}", path.display()))?;
    write(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::bail;

    #[test]
    fn a_failed_write_keeps_the_old_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("isa-atomic-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out.json");
        write(&path, b"good").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"good");
        // A writer failing half-way (as on a full disk): the old file stays whole.
        let err = write_with(&path, |tmp| {
            fs::write(tmp, b"par").unwrap();
            bail!("writing {}: No space left on device", path.display())
        })
        .unwrap_err();
        assert!(
            format!("{err:#}").contains("out.json: No space left"),
            "{err:#}"
        );
        assert_eq!(fs::read(&path).unwrap(), b"good");
        assert!(!tmp_path(&path).exists());
        write_json(&path, &[1, 2]).unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "[\n  1,\n  2\n]");
        assert!(!tmp_path(&path).exists());
        // A folder that does not exist: the error names the file.
        let err = write(&dir.join("no/such/f.json"), b"x").unwrap_err();
        assert!(format!("{err:#}").contains("writing "), "{err:#}");
        fs::remove_dir_all(&dir).ok();
    }

    /// A named pipe (as `/dev/null` or `/dev/stdout`, not a regular file) is written in
    /// place: the reader at its other end gets the bytes and the pipe stays a pipe. Renamed
    /// over, as before, `/dev/null` became a regular file when the tests ran as root.
    #[cfg(unix)]
    #[test]
    fn a_device_or_pipe_is_written_in_place_not_replaced() {
        use std::io::Read;
        use std::os::unix::fs::FileTypeExt;
        let dir = std::env::temp_dir().join(format!("isa-atomic-fifo-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("pipe.json");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        assert!(made.is_ok_and(|s| s.success()), "mkfifo {}", fifo.display());
        let at = fifo.clone();
        // Opening a pipe for reading waits for its writer; a rename would leave it waiting
        // (the thread is then left behind, and the assertions below fail).
        let reader = std::thread::spawn(move || {
            let mut text = String::new();
            File::open(&at).unwrap().read_to_string(&mut text).unwrap();
            text
        });
        write_json(&fifo, &[1, 2]).unwrap();
        assert!(fs::metadata(&fifo).unwrap().file_type().is_fifo());
        assert!(!tmp_path(&fifo).exists());
        assert_eq!(reader.join().unwrap(), "[\n  1,\n  2\n]");
        fs::remove_dir_all(&dir).ok();
    }
}
