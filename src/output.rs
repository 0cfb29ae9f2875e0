//! Writing output files so that a failure never leaves a partial file behind and never
//! destroys what was there before.

use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` atomically: into a temporary file beside it, then renamed
/// over `path`. On any error the temporary file is removed and `path` is untouched.
/// See [`write_through`] for symbolic links and special files.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_through(path, |tmp| {
        let mut file = std::fs::File::create(tmp)?;
        file.write_all(bytes)?;
        file.sync_all()
    })
}

/// Lets `write` produce the file at a temporary path beside `path` (same extension,
/// for writers that choose the format by it), then renames it over `path`. On any
/// error the temporary file is removed and `path` is untouched.
///
/// - A symbolic link is followed: the file it points to is replaced, the link stays.
/// - An existing regular file keeps its permissions.
/// - A special file (a pipe, `/dev/null`, `/dev/stdout`, a terminal) is written into,
///   from the finished temporary file, instead of being replaced.
/// - A directory is refused, with nothing written.
pub fn write_through<E: From<io::Error>>(path: &Path, write: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), E> {
    if ends_with_separator(path) {
        return Err(io::Error::new(io::ErrorKind::IsADirectory, "is a directory, expected a file name").into());
    }
    // The kernel follows the links for `metadata` and `canonicalize`, including
    // `/proc`'s (`/dev/stdout` on a pipe); a dangling link is followed by hand.
    let (target, existing) = match std::fs::metadata(path) {
        Ok(meta) if meta.is_file() => (std::fs::canonicalize(path)?, Some(meta)),
        Ok(meta) => (path.to_owned(), Some(meta)),
        Err(e) if e.kind() == io::ErrorKind::NotFound => (resolve_links(path)?, None),
        Err(e) => return Err(e.into()),
    };
    if existing.as_ref().is_some_and(|meta| meta.is_dir()) {
        return Err(io::Error::new(io::ErrorKind::IsADirectory, "is a directory, expected a file name").into());
    }
    let special = existing.as_ref().is_some_and(|meta| !meta.is_file());
    // A special file's directory (`/dev`) is no place for a temporary file.
    let dir = match target.parent() {
        _ if special => std::env::temp_dir(),
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    };
    let name = target.file_name().ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "not a file name"))?;
    let stem = target.file_stem().unwrap_or(name).to_string_lossy();
    let extension = target.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    let tmp = dir.join(format!(".{stem}.tmp-{}{extension}", std::process::id()));
    let result = write(&tmp).and_then(|()| {
        match &existing {
            Some(_) if special => {
                // A pipe or a device: copy into it, as a shell redirection would.
                let mut into = std::fs::OpenOptions::new().write(true).open(&target)?;
                io::copy(&mut std::fs::File::open(&tmp)?, &mut into)?;
                into.flush()?;
                std::fs::remove_file(&tmp)?;
            }
            Some(meta) => {
                std::fs::set_permissions(&tmp, meta.permissions())?;
                std::fs::rename(&tmp, &target)?;
            }
            None => std::fs::rename(&tmp, &target)?,
        }
        Ok(())
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Fails early, before the work (a two-minute drive, a plan), if `out` cannot be
/// written: its directory must exist and it must not be a directory.
pub fn check_writable(out: &Path) -> Result<(), String> {
    let dir = match out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(format!("{}: directory {} does not exist", out.display(), dir.display()));
    }
    if out.is_dir() || ends_with_separator(out) {
        return Err(format!("{}: is a directory, expected a file name", out.display()));
    }
    Ok(())
}

/// `path` with its symbolic links followed to the file they point to, which does not
/// exist yet; `path` itself if it is not a link.
fn resolve_links(path: &Path) -> io::Result<PathBuf> {
    let mut target = path.to_owned();
    // As the kernel does (its limit is 40), give up on long chains and loops.
    for _ in 0..40 {
        match std::fs::symlink_metadata(&target) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let link = std::fs::read_link(&target)?;
                target = match target.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                };
            }
            _ => return Ok(target),
        }
    }
    Err(io::Error::new(io::ErrorKind::InvalidInput, "too many levels of symbolic links"))
}

fn ends_with_separator(path: &Path) -> bool {
    path.as_os_str().to_string_lossy().ends_with(std::path::MAIN_SEPARATOR)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failures_leave_the_old_file() {
        let dir = std::env::temp_dir().join(format!("apprentice-output-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out.json");
        write_atomically(&path, b"first").unwrap();
        write_atomically(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        // A directory in the way: the rename fails, nothing is left behind.
        let blocked = dir.join("blocked");
        std::fs::create_dir_all(blocked.join("inner")).unwrap();
        assert!(write_atomically(&blocked, b"x").is_err());
        let leftovers = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains(".tmp-"));
        assert_eq!(leftovers.count(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn links_are_followed_modes_kept_and_special_files_written_into() {
        use std::os::unix::fs::{FileTypeExt, PermissionsExt, symlink};
        let dir = std::env::temp_dir().join(format!("apprentice-output-links-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        // A link (relative, as `ln -s` makes them) to a file: the file changes, the link stays.
        let file = dir.join("target.json");
        std::fs::write(&file, "old").unwrap();
        std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600)).unwrap();
        let link = dir.join("link.json");
        symlink("target.json", &link).unwrap();
        write_atomically(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read(&file).unwrap(), b"new");
        assert_eq!(std::fs::metadata(&file).unwrap().permissions().mode() & 0o777, 0o600);
        // A dangling link: its target is created.
        let dangling = dir.join("dangling.json");
        symlink("later.json", &dangling).unwrap();
        write_atomically(&dangling, b"made").unwrap();
        assert_eq!(std::fs::read(dir.join("later.json")).unwrap(), b"made");
        // A loop of links is refused, and nothing is left behind.
        symlink("b.json", dir.join("a.json")).unwrap();
        symlink("a.json", dir.join("b.json")).unwrap();
        assert!(write_atomically(&dir.join("a.json"), b"x").is_err());
        // A device is written into, not replaced; a full one reports its error.
        write_atomically(Path::new("/dev/null"), b"gone").unwrap();
        assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());
        if Path::new("/dev/full").exists() {
            assert!(write_atomically(Path::new("/dev/full"), b"x").is_err());
            assert!(!std::fs::metadata("/dev/full").unwrap().is_file());
        }
        // A directory, or a name ending in a separator, is refused.
        assert_eq!(write_atomically(&dir, b"x").unwrap_err().kind(), io::ErrorKind::IsADirectory);
        let slash = PathBuf::from(format!("{}/", file.display()));
        assert_eq!(write_atomically(&slash, b"x").unwrap_err().kind(), io::ErrorKind::IsADirectory);
        assert_eq!(std::fs::read(&file).unwrap(), b"new");
        let leftovers = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains(".tmp-"));
        assert_eq!(leftovers.count(), 0);
        let in_dev = std::fs::read_dir("/dev").unwrap().filter(|e| {
            e.as_ref().unwrap().file_name().to_string_lossy().contains(&format!(".tmp-{}", std::process::id()))
        });
        assert_eq!(in_dev.count(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
