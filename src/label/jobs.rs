//! What to label: the drives a folder holds, frames of a KITTI object folder or a frame list,
//! and shards of them.

use crate::error::{Error, Result};
use crate::frame::{kitti_frame_ids, kitti_root, Drive, FrameFiles, KittiPaths};
use std::collections::HashSet;
use std::path::Path;

/// One frame to label: the drive it belongs to, its place in the drive and its files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Job {
    /// The drive's name: its outputs go to `OUT/<drive>/`; empty for `--kitti` and frame
    /// lists, whose outputs go to `OUT/` itself.
    pub drive: String,
    /// Position of the frame in its drive's recording order (for `--render-every`).
    pub index: usize,
    pub frame: FrameFiles,
}

impl Job {
    /// The frame's own name: the stem of its output files.
    pub fn id(&self) -> &str {
        &self.frame.name
    }

    /// `drive/frame`, or the frame alone outside drives: unique within a run.
    pub fn key(&self) -> String {
        if self.drive.is_empty() {
            self.frame.name.clone()
        } else {
            format!("{}/{}", self.drive, self.frame.name)
        }
    }
}

fn single(index: usize, frame: FrameFiles) -> Job {
    Job {
        drive: String::new(),
        index,
        frame,
    }
}

fn kitti_job(dir: &Path, index: usize, id: &str) -> Result<Job> {
    Ok(single(index, KittiPaths::new(dir, id)?.files(id)))
}

/// Every frame of `drives`, each under its drive's name.
pub fn drive_jobs(drives: &[Drive]) -> Result<Vec<Job>> {
    let jobs: Vec<Job> = drives
        .iter()
        .flat_map(|d| {
            d.frames.iter().enumerate().map(|(index, f)| Job {
                drive: d.name.clone(),
                index,
                frame: f.clone(),
            })
        })
        .collect();
    check_unique(&jobs)?;
    Ok(jobs)
}

/// The frames of a KITTI-layout folder: `ids`, or every scan in `velodyne/` when empty.
pub fn kitti_jobs(dir: &Path, ids: &[String]) -> Result<Vec<Job>> {
    let ids = if ids.is_empty() {
        kitti_frame_ids(dir)?
    } else {
        ids.to_vec()
    };
    let jobs: Vec<Job> = ids
        .iter()
        .enumerate()
        .map(|(k, id)| kitti_job(dir, k, id))
        .collect::<Result<_>>()?;
    check_unique(&jobs)?;
    Ok(jobs)
}

/// A frame list: one frame a line, either `ID` (a frame of the KITTI folder `kitti`) or
/// `POINTS IMAGE CALIB` (paths, relative to `base`; the id is the points file's stem).
/// Blank lines and `#` comments are skipped.
pub fn list_jobs(text: &str, base: &Path, kitti: Option<&Path>) -> Result<Vec<Job>> {
    // Checked once up front: a bad folder is one error, not one per line.
    if let Some(dir) = kitti {
        kitti_root(dir)?;
    }
    let mut jobs = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        let at = |m: &str| Error::invalid("frames", format!("line {}: {m}", n + 1));
        jobs.push(match f.as_slice() {
            [id] => match kitti {
                Some(dir) => kitti_job(dir, jobs.len(), id)?,
                None => return Err(at("a bare frame id needs --kitti DIR")),
            },
            [p, i, c] => {
                let points = base.join(p);
                let id = points
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .ok_or_else(|| at("the points path has no file name"))?
                    .to_string();
                single(
                    jobs.len(),
                    FrameFiles {
                        name: id,
                        points,
                        image: base.join(i),
                        calib: vec![base.join(c)],
                        oxts: None,
                    },
                )
            }
            _ => {
                return Err(at(&format!(
                    "expected `ID` or `POINTS IMAGE CALIB`, got {} fields",
                    f.len()
                )))
            }
        });
    }
    check_unique(&jobs)?;
    Ok(jobs)
}

/// A frame or drive name used as a file or folder name.
fn bad_name(s: &str) -> bool {
    s.is_empty() || s.contains(['/', '\\']) || s.starts_with('.')
}

/// Two frames with one id in a drive would write one set of files: refuse the list instead.
fn check_unique(jobs: &[Job]) -> Result<()> {
    let mut seen = HashSet::new();
    for j in jobs {
        if bad_name(j.id()) || (!j.drive.is_empty() && bad_name(&j.drive)) {
            return Err(Error::invalid(
                "frames",
                format!("frame {:?} cannot name an output file", j.key()),
            ));
        }
        if !seen.insert(j.key()) {
            return Err(Error::invalid(
                "frames",
                format!("frame {:?} is listed twice", j.key()),
            ));
        }
    }
    Ok(())
}

/// Shard `index` of `count` (0-based, as Kubernetes' `JOB_COMPLETION_INDEX`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Default for Shard {
    fn default() -> Self {
        Shard { index: 0, count: 1 }
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    /// `I/N` with `0 <= I < N`.
    fn from_str(s: &str) -> std::result::Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("shard {s:?}: expected I/N, e.g. 0/4"))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| format!("shard {s:?}: {i:?} is not a number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("shard {s:?}: {n:?} is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("shard {s:?}: need 0 <= I < N"));
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// This shard's part of `n` items: contiguous, sizes differing by at most one, and the
    /// ranges of all shards tile `0..n` exactly.
    pub fn range(&self, n: usize) -> std::ops::Range<usize> {
        self.index * n / self.count..(self.index + 1) * n / self.count
    }

    /// This shard's whole drives: the sorted drive names cut into N contiguous ranges (with
    /// `--track`, a drive is tracked by the one worker that labels all of it).
    pub fn select_drives(&self, mut jobs: Vec<Job>) -> Vec<Job> {
        let mut names: Vec<String> = jobs.iter().map(|j| j.drive.clone()).collect();
        names.sort();
        names.dedup();
        let mine: HashSet<&String> = names[self.range(names.len())].iter().collect();
        jobs.retain(|j| mine.contains(&j.drive));
        jobs.sort_by(|a, b| (&a.drive, a.id()).cmp(&(&b.drive, b.id())));
        jobs
    }

    /// This shard's jobs of the list sorted by (drive, frame) (every worker sorts alike,
    /// whatever order its list came in).
    pub fn select(&self, mut jobs: Vec<Job>) -> Vec<Job> {
        jobs.sort_by(|a, b| (&a.drive, a.id()).cmp(&(&b.drive, b.id())));
        let r = self.range(jobs.len());
        jobs.drain(r).collect()
    }
}

/// A job with no files, for tests.
#[cfg(test)]
pub(super) fn tests_job(id: &str) -> Job {
    use std::path::PathBuf;
    single(
        0,
        FrameFiles {
            name: id.into(),
            points: PathBuf::new(),
            image: PathBuf::new(),
            calib: vec![],
            oxts: None,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(id: &str) -> Job {
        tests_job(id)
    }

    #[test]
    fn shards_tile_the_list_without_overlap_or_gap() {
        for n in [0usize, 1, 2, 7, 22, 100] {
            for count in [1usize, 2, 3, 5, 8, 30] {
                let mut covered = Vec::new();
                for index in 0..count {
                    let r = Shard { index, count }.range(n);
                    assert!(r.len() <= n / count + 1, "n={n} count={count}");
                    covered.extend(r);
                }
                assert_eq!(covered, (0..n).collect::<Vec<_>>(), "n={n} count={count}");
            }
        }
        // Input order does not matter: every worker sorts.
        let a = Shard { index: 1, count: 2 }.select(vec![job("c"), job("a"), job("d"), job("b")]);
        assert_eq!(a, vec![job("c"), job("d")]);
    }

    #[test]
    fn shard_syntax() {
        assert_eq!("2/4".parse::<Shard>(), Ok(Shard { index: 2, count: 4 }));
        for bad in ["4/4", "1/0", "x/2", "3", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn frame_lists() {
        let dir = std::env::temp_dir();
        let j = list_jobs("# drive 7\na/000001.bin a/1.png a/1.txt\n\n", &dir, None).unwrap();
        assert_eq!(j[0].id(), "000001");
        assert_eq!(j[0].frame.image, dir.join("a/1.png"));
        let e = list_jobs("000001\n", &dir, None).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("--kitti"), "{e}");
        let e = list_jobs("a/x.bin i c\nb/x.bin i c\n", &dir, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("listed twice"), "{e}");
        let e = list_jobs("a b\n", &dir, None).unwrap_err().to_string();
        assert!(e.contains("2 fields"), "{e}");
    }
}
