//! The weight store: the weights planning reads, swapped live.
//!
//! Planning takes the current weights with one atomic load (`arc_swap::ArcSwap`: no lock, no
//! wait, no allocation) and keeps that `Arc` for the whole plan, so a plan uses exactly one
//! version. A new version is validated (layout and length, finite, non-negative, newer than the
//! current one), persisted in the state directory, and only then swapped in: a restarted service
//! resumes with the last accepted version.
//!
//! A persisted version is a file `weights-<version>.json`: a first line `crc32 <hex>` over the
//! rest, then the JSON weight file (`planner::Weights::to_json`). It is written to a temporary
//! file, fsynced, renamed into place, and the directory fsynced. The newest three are kept; at
//! start the newest that reads back whole and checks is used, and any that does not is reported.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arc_swap::ArcSwap;
use planner::Weights;

/// Persisted versions kept in the state directory.
const KEEP: usize = 3;

/// Why new weights were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("invalid weights: {0}")]
    Invalid(String),
    #[error("version {offered} is not newer than the current {current}")]
    NotNewer { offered: u64, current: u64 },
    #[error("could not persist: {0}")]
    Persist(String),
}

/// Why the store could not start.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("state directory {path}: {source}")]
    StateDir { path: PathBuf, source: std::io::Error },
    #[error("weights file {path}: {reason}")]
    WeightsFile { path: PathBuf, reason: String },
}

/// Where the weights at start came from, for the log.
#[derive(Debug, Clone, PartialEq)]
pub enum Origin {
    BuiltIn,
    File(PathBuf),
    Persisted(PathBuf),
}

/// A persisted file that could not be used, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Skipped {
    pub path: PathBuf,
    pub reason: String,
}

pub struct WeightsStore {
    current: ArcSwap<Weights>,
    state_dir: Option<PathBuf>,
}

impl WeightsStore {
    /// The store at start: the newest valid version among the persisted ones (in `state_dir`),
    /// the `--weights` file and the built-in hand-set weights (version 0). Persisted files that
    /// are corrupt are returned in `Skipped` (and left in place for inspection).
    pub fn open(
        state_dir: Option<&Path>,
        weights_file: Option<&Path>,
    ) -> Result<(Self, Origin, Vec<Skipped>), StoreError> {
        let mut best = (Weights::hand_set(), Origin::BuiltIn);
        if let Some(path) = weights_file {
            let w = read_weights_file(path)
                .map_err(|reason| StoreError::WeightsFile { path: path.to_path_buf(), reason })?;
            if w.version >= best.0.version {
                best = (w, Origin::File(path.to_path_buf()));
            }
        }
        let mut skipped = Vec::new();
        if let Some(dir) = state_dir {
            fs::create_dir_all(dir).map_err(|source| StoreError::StateDir { path: dir.to_path_buf(), source })?;
            for (version, path) in
                persisted(dir).map_err(|source| StoreError::StateDir { path: dir.to_path_buf(), source })?
            {
                match read_persisted(&path) {
                    Ok(w) if w.version == version => {
                        if w.version > best.0.version {
                            best = (w, Origin::Persisted(path));
                        }
                        break;
                    }
                    Ok(w) => skipped.push(Skipped {
                        path,
                        reason: format!("holds version {} under the name of {version}", w.version),
                    }),
                    Err(reason) => skipped.push(Skipped { path, reason }),
                }
            }
        }
        let store =
            WeightsStore { current: ArcSwap::from_pointee(best.0), state_dir: state_dir.map(Path::to_path_buf) };
        Ok((store, best.1, skipped))
    }

    /// The current weights: one atomic load, no lock.
    #[inline]
    pub fn load(&self) -> Arc<Weights> {
        self.current.load_full()
    }

    /// Validates, persists and swaps in `w`; its version on success.
    pub fn replace(&self, w: Weights) -> Result<u64, Rejection> {
        let current = self.current.load().version;
        if w.version <= current {
            return Err(Rejection::NotNewer { offered: w.version, current });
        }
        // `Weights` cannot be built unvalidated; check again all the same, the rule is cheap.
        if let Some((i, v)) = w.parameters().iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= 0.0)) {
            return Err(Rejection::Invalid(format!("parameter {i} = {v}")));
        }
        if let Some(dir) = &self.state_dir {
            persist(dir, &w).map_err(|e| Rejection::Persist(e.to_string()))?;
        }
        let version = w.version;
        self.current.store(Arc::new(w));
        Ok(version)
    }
}

/// Reads a JSON weight file.
pub fn read_weights_file(path: &Path) -> Result<Weights, String> {
    let text = fs::read_to_string(path).map_err(|e| e.to_string())?;
    Weights::from_json(&text).map_err(|e| e.to_string())
}

/// The persisted files, newest version first.
fn persisted(dir: &Path) -> std::io::Result<Vec<(u64, PathBuf)>> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir)? {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if let Some(v) =
            name.strip_prefix("weights-").and_then(|r| r.strip_suffix(".json")).and_then(|v| v.parse::<u64>().ok())
        {
            out.push((v, path));
        }
    }
    out.sort_by_key(|v| std::cmp::Reverse(v.0));
    Ok(out)
}

fn read_persisted(path: &Path) -> Result<Weights, String> {
    let text = fs::read_to_string(path).map_err(|e| e.to_string())?;
    let (head, body) = text.split_once('\n').ok_or("no checksum line")?;
    let want =
        head.strip_prefix("crc32 ").and_then(|h| u32::from_str_radix(h.trim(), 16).ok()).ok_or("no checksum line")?;
    let got = crc32fast::hash(body.as_bytes());
    if got != want {
        return Err(format!("checksum {got:08x}, the file says {want:08x}"));
    }
    Weights::from_json(body).map_err(|e| e.to_string())
}

/// Writes `w` as `weights-<version>.json` atomically (temporary file, fsync, rename, directory
/// fsync), then removes all but the newest [`KEEP`].
fn persist(dir: &Path, w: &Weights) -> std::io::Result<()> {
    let body = w.to_json();
    let text = format!("crc32 {:08x}\n{body}", crc32fast::hash(body.as_bytes()));
    let path = dir.join(format!("weights-{}.json", w.version));
    let tmp = dir.join(format!(".weights-{}.json.tmp", w.version));
    {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
    }
    fs::rename(&tmp, &path)?;
    fs::File::open(dir)?.sync_all()?;
    for (_, old) in persisted(dir)?.into_iter().skip(KEEP) {
        let _ = fs::remove_file(old);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn versioned(v: u64) -> Weights {
        let mut w = Weights::hand_set();
        w.version = v;
        w
    }

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("planner-store-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn only_newer_versions_are_accepted_and_a_restart_resumes_with_the_last() {
        let dir = scratch("resume");
        let (store, origin, skipped) = WeightsStore::open(Some(&dir), None).unwrap();
        assert_eq!((origin, skipped.len(), store.load().version), (Origin::BuiltIn, 0, 0));
        assert_eq!(store.replace(versioned(3)), Ok(3));
        assert_eq!(store.replace(versioned(3)), Err(Rejection::NotNewer { offered: 3, current: 3 }));
        assert_eq!(store.replace(versioned(2)), Err(Rejection::NotNewer { offered: 2, current: 3 }));
        for v in 4..=8 {
            assert_eq!(store.replace(versioned(v)), Ok(v));
        }
        assert_eq!(persisted(&dir).unwrap().len(), KEEP);
        drop(store);
        let (store, origin, _) = WeightsStore::open(Some(&dir), None).unwrap();
        assert_eq!(store.load().version, 8);
        assert_eq!(origin, Origin::Persisted(dir.join("weights-8.json")));
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_corrupt_state_file_is_reported_and_the_last_good_one_used() {
        let dir = scratch("corrupt");
        let (store, _, _) = WeightsStore::open(Some(&dir), None).unwrap();
        store.replace(versioned(5)).unwrap();
        store.replace(versioned(6)).unwrap();
        drop(store);
        // A byte flipped in the newest; the one before is intact.
        let newest = dir.join("weights-6.json");
        let mut bytes = fs::read(&newest).unwrap();
        let at = bytes.len() / 2;
        bytes[at] ^= 0x01;
        fs::write(&newest, bytes).unwrap();
        let (store, origin, skipped) = WeightsStore::open(Some(&dir), None).unwrap();
        assert_eq!(store.load().version, 5);
        assert_eq!(origin, Origin::Persisted(dir.join("weights-5.json")));
        assert_eq!(skipped.len(), 1);
        assert!(skipped[0].reason.contains("checksum"), "{:?}", skipped[0]);
        // Every persisted file unreadable: the built-in weights.
        fs::write(dir.join("weights-5.json"), "garbage").unwrap();
        let (store, origin, skipped) = WeightsStore::open(Some(&dir), None).unwrap();
        assert_eq!((store.load().version, origin, skipped.len()), (0, Origin::BuiltIn, 2));
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_weights_file_counts_unless_a_newer_version_was_persisted() {
        let dir = scratch("file");
        fs::create_dir_all(&dir).unwrap();
        let file = dir.join("w.json");
        fs::write(&file, versioned(4).to_json()).unwrap();
        let state = dir.join("state");
        let (store, origin, _) = WeightsStore::open(Some(&state), Some(&file)).unwrap();
        assert_eq!((store.load().version, origin), (4, Origin::File(file.clone())));
        store.replace(versioned(9)).unwrap();
        drop(store);
        let (store, _, _) = WeightsStore::open(Some(&state), Some(&file)).unwrap();
        assert_eq!(store.load().version, 9);
        fs::write(&file, "{").unwrap();
        assert!(matches!(WeightsStore::open(Some(&state), Some(&file)), Err(StoreError::WeightsFile { .. })));
        let _ = fs::remove_dir_all(&dir);
    }
}
