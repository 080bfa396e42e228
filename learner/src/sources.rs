//! Where demonstrations come from: a directory of CommonRoad recordings ([`crate::data`]) or
//! of a service's episode log ([`crate::logs`]), told apart by what the directory holds.

use std::path::Path;

use crate::data::{self, Demonstration, Split};
use crate::logs;

/// Every demonstration in `dir`: a service's episode log (all of it train), or CommonRoad files
/// with their split ([`data::load_recordings`]).
pub fn load_dir(dir: &Path, default: Split, min_future_s: f64) -> Result<Vec<Demonstration>, String> {
    load_dir_only(dir, default, min_future_s, None)
}

/// [`load_dir`], reading only the files of split `only` (when given): a validation set without
/// parsing the training files.
pub fn load_dir_only(
    dir: &Path,
    default: Split,
    min_future_s: f64,
    only: Option<Split>,
) -> Result<Vec<Demonstration>, String> {
    if logs::is_log(dir) {
        let (demos, _) = logs::load(dir, min_future_s)?;
        return Ok(demos.into_iter().filter(|d| only.is_none_or(|s| s == d.split)).collect());
    }
    data::load_recordings(dir, default, min_future_s, only)
}
