//! File-system helpers: atomic writes (temp file + rename) and whole-file
//! reads whose errors name the file.

use crate::{Error, Result};
use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Open an input file for reading, refusing what is not a regular file
/// (a directory, a device such as `/dev/zero`, a FIFO that would block, a
/// socket), through symbolic links; the error names the file and says what
/// it is. A symbolic-link loop is named as such, not as a missing file.
pub fn open_regular(path: &Path) -> Result<fs::File> {
    regular_file(path).map_err(|e| Error::io(path, e))
}

/// [`open_regular`] with a plain I/O error (for crates with their own
/// error type): the message says what the file is.
pub fn regular_file(path: &Path) -> std::io::Result<fs::File> {
    let meta = fs::metadata(path).map_err(|e| {
        if e.raw_os_error() == Some(ELOOP) {
            std::io::Error::new(e.kind(), "a loop of symbolic links")
        } else {
            e
        }
    })?;
    if !meta.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("not a regular file ({})", file_kind(&meta)),
        ));
    }
    fs::File::open(path)
}

/// The whole of a regular file ([`regular_file`]), as a plain I/O error.
pub fn read_regular(path: &Path) -> std::io::Result<Vec<u8>> {
    let mut file = regular_file(path)?;
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut file, &mut bytes)?;
    Ok(bytes)
}

/// The whole of a regular file as UTF-8 ([`regular_file`]); invalid UTF-8
/// is an `InvalidData` error, as with `std::fs::read_to_string`.
pub fn read_regular_to_string(path: &Path) -> std::io::Result<String> {
    String::from_utf8(read_regular(path)?)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
}

/// `ELOOP` on Linux and the BSDs' common value differs; Linux's is 40.
#[cfg(target_os = "linux")]
const ELOOP: i32 = 40;
#[cfg(not(target_os = "linux"))]
const ELOOP: i32 = 62;

/// What a non-regular file is, in words.
fn file_kind(meta: &fs::Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_char_device() || t.is_block_device() {
            return "a device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    "a special file"
}

/// Read a whole regular file ([`open_regular`]); the error names the file.
pub fn read_file(path: &Path) -> Result<Vec<u8>> {
    read_regular(path).map_err(|e| Error::io(path, e))
}

/// Read a whole file as UTF-8 text; the error names the file.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = read_file(path)?;
    String::from_utf8(bytes).map_err(|e| {
        Error::parse(
            path,
            crate::Location::Byte(e.utf8_error().valid_up_to() as u64),
            "not valid UTF-8 text",
        )
    })
}

/// Write a file atomically: `body` writes into a temporary file next to
/// `path`, which is renamed over `path` only when `body` succeeded, so a
/// failed or interrupted write never leaves a half-written output.
pub fn write_atomic<F>(path: &Path, body: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<fs::File>) -> Result<()>,
{
    sweep_stale_temps(path);
    let tmp = temp_path(path);
    let file = fs::File::create(&tmp).map_err(|e| Error::io(path, e))?;
    let mut writer = BufWriter::with_capacity(1 << 20, file);
    let outcome = body(&mut writer).and_then(|()| {
        writer.flush().map_err(|e| Error::io(path, e))?;
        let file = writer
            .into_inner()
            .map_err(|e| Error::io(path, e.into_error()))?;
        file.sync_all().map_err(|e| Error::io(path, e))
    });
    match outcome {
        Ok(()) => fs::rename(&tmp, path).map_err(|e| {
            let _ = fs::remove_file(&tmp);
            Error::io(path, e)
        }),
        Err(e) => {
            let _ = fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// Write bytes to a file atomically (see [`write_atomic`]).
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes).map_err(|e| Error::io(path, e)))
}

/// Removes, once per folder and process, the temp files that interrupted
/// earlier writes left there (`.{name}.tmp-{pid}` of a process that no
/// longer runs), so a rerun into the same folder cleans up after a killed
/// one. One listing per folder, not per write (a dataset writes thousands
/// of tiles into one folder). Best effort: a file that cannot be removed
/// stays. Only where a process's liveness can be told (`/proc`); elsewhere
/// nothing is removed.
fn sweep_stale_temps(path: &Path) {
    static SWEPT: std::sync::Mutex<Option<std::collections::HashSet<PathBuf>>> =
        std::sync::Mutex::new(None);
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !Path::new("/proc/self").exists() {
        return;
    }
    {
        let Ok(mut swept) = SWEPT.lock() else {
            return;
        };
        if !swept
            .get_or_insert_with(Default::default)
            .insert(dir.to_path_buf())
        {
            return;
        }
    }
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    let me = std::process::id();
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let pid = file
            .strip_prefix('.')
            .and_then(|f| f.rsplit_once(".tmp-"))
            .and_then(|(_, pid)| pid.parse::<u32>().ok());
        if let Some(pid) = pid
            && pid != me
            && !Path::new("/proc").join(pid.to_string()).exists()
        {
            let _ = fs::remove_file(e.path());
        }
    }
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// The lower-cased extension of a path (without the dot), or "".
pub fn extension_lower(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_os = "linux")]
    #[test]
    fn a_write_sweeps_the_temp_files_of_dead_writers_only() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("o.pcd");
        // Dead writers (pid beyond the kernel's limit) of this output and of
        // another, and a live one (us: another of our writes may be in
        // flight).
        let dead = dir.path().join(".o.pcd.tmp-4294967");
        let live = dir
            .path()
            .join(format!(".o.pcd.tmp-{}", std::process::id()));
        let other = dir.path().join(".p.pcd.tmp-4294967");
        for f in [&dead, &live, &other] {
            fs::write(f, b"half").unwrap();
        }
        write_bytes_atomic(&out, b"whole").unwrap();
        // The folder's first write sweeps every dead writer's temp file.
        assert!(!dead.exists());
        assert!(!other.exists());
        assert_eq!(fs::read(&out).unwrap(), b"whole");
        // Our own pid's temp is the one write_atomic itself used and renamed.
        assert!(!live.exists());
    }

    #[cfg(unix)]
    #[test]
    fn special_files_are_refused_by_name_before_any_read() {
        let dir = tempfile::tempdir().unwrap();
        // A symbolic link to a device that never ends.
        let z = dir.path().join("z.ply");
        std::os::unix::fs::symlink("/dev/zero", &z).unwrap();
        let e = read_file(&z).unwrap_err().to_string();
        assert!(
            e.contains("z.ply") && e.contains("not a regular file (a device)"),
            "{e}"
        );
        // A FIFO: opening it would block; refused first.
        let f = dir.path().join("f.ply");
        let ok = std::process::Command::new("mkfifo")
            .arg(&f)
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            let e = read_file(&f).unwrap_err().to_string();
            assert!(e.contains("a FIFO"), "{e}");
        }
        // A directory, a loop of links, a missing file.
        let e = read_file(dir.path()).unwrap_err().to_string();
        assert!(e.contains("a directory"), "{e}");
        let (a, b) = (dir.path().join("a.ply"), dir.path().join("b.ply"));
        std::os::unix::fs::symlink(&b, &a).unwrap();
        std::os::unix::fs::symlink(&a, &b).unwrap();
        let e = read_file(&a).unwrap_err().to_string();
        assert!(e.contains("a loop of symbolic links"), "{e}");
        let e = read_file(&dir.path().join("none.ply"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("none.ply"), "{e}");
        // A regular file through a link reads.
        let real = dir.path().join("real.txt");
        fs::write(&real, b"x").unwrap();
        let l = dir.path().join("l.txt");
        std::os::unix::fs::symlink(&real, &l).unwrap();
        assert_eq!(read_file(&l).unwrap(), b"x");
    }

    #[test]
    fn atomic_write_leaves_nothing_on_failure() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out.bin");
        let r = write_atomic(&out, |_w| Err(Error::invalid("boom")));
        assert!(r.is_err());
        assert!(!out.exists());
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
        write_bytes_atomic(&out, b"ok").unwrap();
        assert_eq!(fs::read(&out).unwrap(), b"ok");
    }
}
