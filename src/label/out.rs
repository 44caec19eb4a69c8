//! The output folder: per-frame files written atomically, the JSON last as the commit mark.

use super::{kitti_lines, Job};
use crate::api::DetectResult;
use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

/// Temporary files older than this in `OUT/.tmp` belong to a killed run (a write takes
/// milliseconds) and are removed at start; younger ones may be another shard's, in flight.
const STALE_TMP: Duration = Duration::from_secs(600);

/// The output folder.
#[derive(Debug, Clone)]
pub struct OutDir {
    pub root: PathBuf,
    /// Set by the first write that found the disk (or quota) full: the run stops there.
    full: Arc<OnceLock<String>>,
}

/// No space left on the device, or over the quota.
fn is_full(e: &std::io::Error) -> bool {
    use std::io::ErrorKind;
    matches!(e.kind(), ErrorKind::StorageFull | ErrorKind::QuotaExceeded)
}

impl OutDir {
    pub fn create(root: &Path) -> Result<OutDir> {
        let io = |p: &Path, e| Error::io(p.display().to_string(), e);
        // The per-frame folders (`label_2/` ..., or `<drive>/label_2/` ...) are made as the
        // first file goes in.
        let tmp = root.join(".tmp");
        std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
        if let Ok(entries) = std::fs::read_dir(&tmp) {
            for e in entries.flatten() {
                let old = e
                    .metadata()
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age > STALE_TMP);
                if old {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        Ok(OutDir {
            root: root.to_path_buf(),
            full: Arc::default(),
        })
    }

    /// `OUT/<drive>/<kind>/<frame>.<ext>` (`OUT/<kind>/...` outside drives).
    fn path(&self, job: &Job, kind: &str, ext: &str) -> PathBuf {
        self.drive_dir(job)
            .join(kind)
            .join(format!("{}.{ext}", job.id()))
    }
    /// `OUT/<drive>/`, or `OUT/` outside drives.
    pub fn drive_dir(&self, job: &Job) -> PathBuf {
        if job.drive.is_empty() {
            self.root.clone()
        } else {
            self.root.join(&job.drive)
        }
    }

    /// `OUT/<drive>/tracked/<kind>/<frame>.<ext>`: a frame's outputs after its drive's tracks.
    pub fn tracked_path(&self, job: &Job, kind: &str, ext: &str) -> PathBuf {
        self.path(job, &format!("tracked/{kind}"), ext)
    }

    pub fn label_path(&self, job: &Job) -> PathBuf {
        self.path(job, "label_2", "txt")
    }
    pub fn points_path(&self, job: &Job) -> PathBuf {
        self.path(job, "labels", "label")
    }
    pub fn json_path(&self, job: &Job) -> PathBuf {
        self.path(job, "json", "json")
    }
    pub fn render_path(&self, job: &Job) -> PathBuf {
        self.path(job, "render", "png")
    }

    /// All three outputs exist (the JSON, written last, is the commit mark; the others are
    /// checked too in case someone deleted them).
    pub fn is_done(&self, job: &Job) -> bool {
        self.json_path(job).is_file()
            && self.label_path(job).is_file()
            && self.points_path(job).is_file()
    }

    /// Writes a frame's three outputs, each atomically, the JSON last.
    pub fn write(&self, job: &Job, result: &DetectResult, labels: &[u8]) -> Result<()> {
        let json = serde_json::to_vec(&DetectResult {
            point_labels: None,
            ..result.clone()
        })
        .map_err(|e| Error::setup_from(format!("serialising {}", job.key()), e))?;
        self.atomic_write(&self.label_path(job), kitti_lines(result).as_bytes())?;
        self.atomic_write(&self.points_path(job), labels)?;
        self.atomic_write(&self.json_path(job), &json)
    }

    /// Writes the rendered view of a frame (`--render-every`).
    pub fn write_render(&self, job: &Job, picture: &image::RgbImage) -> Result<()> {
        self.write_png(&self.render_path(job), job, picture)
    }

    /// A picture of `job` as PNG at `dest`, atomically.
    pub fn write_png(&self, dest: &Path, job: &Job, picture: &image::RgbImage) -> Result<()> {
        let mut png = Vec::new();
        picture
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| Error::setup_from(format!("encoding {}", job.key()), e))?;
        self.atomic_write(dest, &png)
    }

    /// Why the run must stop, once a write found no space: the folder and the error.
    pub fn full(&self) -> Option<&str> {
        self.full.get().map(String::as_str)
    }

    /// An I/O error of a write; the first that says the disk is full stops the run.
    fn failed_write(&self, p: &Path, e: std::io::Error) -> Error {
        if is_full(&e) {
            let _ = self.full.set(format!("{}: {e}", self.root.display()));
        }
        Error::io(p.display().to_string(), e)
    }

    /// Temp file, fsync, rename, fsync of the folder: a reader (or a rerun after kill -9 or a
    /// power loss) sees the old file or the whole new one, never a part, and a finished frame
    /// stays finished.
    pub fn atomic_write(&self, dest: &Path, bytes: &[u8]) -> Result<()> {
        static SEQ: AtomicUsize = AtomicUsize::new(0);
        let name = dest.file_name().and_then(|s| s.to_str()).unwrap_or("out");
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0);
        // Unique across processes and hosts sharing the folder (shards on one volume).
        let tmp = self.root.join(".tmp").join(format!(
            "{name}.{}.{nanos}.{}",
            std::process::id(),
            SEQ.fetch_add(1, Ordering::Relaxed)
        ));
        let io = |p: &Path, e| self.failed_write(p, e);
        let mut f = std::fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
        if let Err(e) = f.write_all(bytes).and_then(|_| f.sync_all()) {
            // A full disk leaves no part-written temp file behind.
            drop(f);
            let _ = std::fs::remove_file(&tmp);
            return Err(io(&tmp, e));
        }
        drop(f);
        let folder = dest.parent().unwrap_or(&self.root);
        std::fs::create_dir_all(folder).map_err(|e| io(folder, e))?;
        std::fs::rename(&tmp, dest).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            io(dest, e)
        })?;
        // The rename lives in the folder's entries: sync them too.
        std::fs::File::open(folder)
            .and_then(|d| d.sync_all())
            .map_err(|e| io(folder, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_leaves_no_temp_file() {
        let root = std::env::temp_dir().join(format!("ryolo-label-test-{}", std::process::id()));
        let out = OutDir::create(&root).unwrap();
        let job = super::super::jobs::tests_job("x");
        let p = out.label_path(&job);
        out.atomic_write(&p, b"one").unwrap();
        out.atomic_write(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(root.join(".tmp")).unwrap().count(), 0);
        assert!(!out.is_done(&job), "label alone is not a finished frame");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_full_disk_fails_the_write_and_leaves_no_temp_file() {
        let root = std::env::temp_dir().join(format!("ryolo-label-full-{}", std::process::id()));
        std::fs::create_dir_all(&root).unwrap();
        // A 64 KiB filesystem (needs root, as the machines and CI run).
        let mounted = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs"])
            .arg(&root)
            .status()
            .is_ok_and(|s| s.success());
        if !mounted {
            eprintln!("SKIPPED: cannot mount a small tmpfs here (not root)");
            return;
        }
        let out = OutDir::create(&root).unwrap();
        let job = super::super::jobs::tests_job("x");
        let p = out.label_path(&job);
        let err = out.atomic_write(&p, &vec![7u8; 256 << 10]).unwrap_err();
        let left = std::fs::read_dir(root.join(".tmp")).unwrap().count();
        let _ = std::process::Command::new("umount").arg(&root).status();
        let _ = std::fs::remove_dir_all(&root);
        assert!(err.to_string().contains("No space left"), "{err}");
        assert_eq!(left, 0, "a temp file was left in OUT/.tmp");
        assert!(!p.exists());
        let why = out.full().expect("the run is told to stop");
        assert!(why.starts_with(&root.display().to_string()), "{why}");
    }
}
