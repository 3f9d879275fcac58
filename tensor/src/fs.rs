//! Atomic file writes, the one way every fathom crate replaces a file: checkpoints, run files
//! (config, metrics, summary) and the data writers (PNG, TIFF, PFM, NPY, CSV).
//!
//! The bytes go to a uniquely named temporary file in the target's folder (`tempfile`), which is
//! flushed, synced and renamed over the target, and the folder is synced so the rename survives a
//! crash. A reader sees either the old file or the whole new one, never a part. On any failure the
//! temporary file is removed (it is deleted when dropped unless it was persisted).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::{Error, Result};

/// Writes `path` atomically: `body` fills a buffered temporary file beside it (it may seek), which
/// then replaces `path`. Errors name `op` and the path.
pub fn write_atomic(
    op: &'static str,
    path: &Path,
    body: impl FnOnce(&mut BufWriter<&mut File>) -> Result<()>,
) -> Result<()> {
    let fail = |what: &str, e: &dyn std::fmt::Display| {
        Error::invalid(op, format!("{}: {what}: {e}", path.display()))
    };
    if path.file_name().is_none() {
        return Err(fail("not a file path", &"it has no file name"));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".fathom-")
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(|e| fail("cannot create a temporary file in its folder", &e))?;
    {
        let mut w = BufWriter::new(tmp.as_file_mut());
        body(&mut w)?;
        w.flush().map_err(|e| fail("cannot write", &e))?;
    }
    tmp.as_file()
        .sync_all()
        .map_err(|e| fail("cannot sync", &e))?;
    tmp.persist(path)
        .map_err(|e| fail("cannot rename the temporary file onto it", &e.error))?;
    // The rename is durable once the folder's entry is; not every platform can open a folder.
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically (see [`write_atomic`]).
pub fn write_bytes_atomic(op: &'static str, path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(op, path, |w| {
        w.write_all(bytes)
            .map_err(|e| Error::invalid(op, format!("{}: cannot write: {e}", path.display())))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("fathom-fs-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect()
    }

    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let d = scratch("ok");
        let p = d.join("a.txt");
        write_bytes_atomic("test", &p, b"old").unwrap();
        write_bytes_atomic("test", &p, b"new contents").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new contents");
        assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_failing_body_keeps_the_old_file_and_removes_its_temporary() {
        let d = scratch("fail");
        let p = d.join("a.txt");
        write_bytes_atomic("test", &p, b"old").unwrap();
        let r = write_atomic("test", &p, |w| {
            w.write_all(b"half").unwrap();
            Err(Error::invalid("test", "encoder failed"))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn errors_name_the_path() {
        let p = Path::new("/nonexistent-fathom-dir/x.bin");
        let e = write_bytes_atomic("save", p, b"x").unwrap_err().to_string();
        assert!(e.contains("/nonexistent-fathom-dir/x.bin"), "{e}");
    }
}
