//! Two methods on the same episodes: the mean difference of their L2 to the human at 3 s and
//! a 95 % bootstrap interval for it that resamples drives, not episodes.
//!
//! A split's episodes are not independent: each vehicle gives one every second while it has
//! recorded future, and its episodes share its driving (the test split is 147 episodes of 31
//! vehicles). Resampling episodes would treat them as 147 draws and give an interval too
//! narrow; resampling drives (each with all its episodes) keeps what they share together.
//! An ordering of two rows of the tables is told apart from noise only when the interval
//! leaves out 0.

use rand::{RngExt, SeedableRng};
use rand_xorshift::XorShiftRng;

/// Resamples behind each interval.
pub const RESAMPLES: usize = 10_000;
/// The resampling's seed: the same interval on every run and machine.
pub const SEED: u64 = 2019;

/// `b − a` over the episodes both methods planned.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Paired {
    pub a: String,
    pub b: String,
    pub episodes: usize,
    /// Drives (recorded vehicles, or logged streams) the episodes come from.
    pub drives: usize,
    /// Mean of `b − a`, m.
    pub mean: f64,
    /// The 2.5 % and 97.5 % quantiles of the mean over drive-resampled splits, m.
    pub lo: f64,
    pub hi: f64,
    /// Episodes where `b` is nearer to the human than `a` by more than 1 cm, and farther.
    pub b_nearer: usize,
    pub b_farther: usize,
    /// Episodes where the human changes lanes, and their share of `mean` (their sum of `b − a`
    /// over all `episodes`, m), so that `mean − lane_change_part` is the keep-lane episodes'
    /// share: a planner kept in its lane can lose to one that changes lanes only there.
    pub lane_change_episodes: usize,
    pub lane_change_part: f64,
}

/// One episode of a comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode<'a> {
    /// The drive it comes from ([`drive_of`]).
    pub drive: &'a str,
    /// Each method's L2 at 3 s (`None` where it made no plan; the episode is then left out).
    pub a: Option<f64>,
    pub b: Option<f64>,
    /// Whether the human changes lanes in it.
    pub lane_change: bool,
}

impl Paired {
    /// Whether the interval leaves out 0, so that the sign of `mean` is told apart from noise.
    pub fn decided(&self) -> bool {
        self.lo > 0.0 || self.hi < 0.0
    }
}

/// The drive an episode comes from: its name up to the `@` of its start (a recording's file
/// and vehicle, `FILE/vehicle-N@STEP`, or a log's stream, `log/stream-ID@STEP`).
pub fn drive_of(episode: &str) -> &str {
    episode.rsplit_once('@').map_or(episode, |(d, _)| d)
}

/// How many drives `episodes` (names) come from.
pub fn drive_count<'a>(episodes: impl IntoIterator<Item = &'a str>) -> usize {
    let mut drives: Vec<&str> = episodes.into_iter().map(drive_of).collect();
    drives.sort_unstable();
    drives.dedup();
    drives.len()
}

/// Compares `b` with `a` over `each` episode both planned. `None` if no episode has both.
pub fn paired(a: &str, b: &str, each: &[Episode]) -> Option<Paired> {
    // Drives in order of first appearance, each with its differences.
    let mut drives: Vec<(&str, Vec<f64>)> = Vec::new();
    let (mut lane_change_episodes, mut lane_change_sum) = (0, 0.0);
    for e in each {
        let (Some(la), Some(lb)) = (e.a, e.b) else { continue };
        if e.lane_change {
            lane_change_episodes += 1;
            lane_change_sum += lb - la;
        }
        match drives.iter_mut().find(|(d, _)| *d == e.drive) {
            Some((_, ds)) => ds.push(lb - la),
            None => drives.push((e.drive, vec![lb - la])),
        }
    }
    let diffs: Vec<f64> = drives.iter().flat_map(|(_, ds)| ds.iter().copied()).collect();
    if diffs.is_empty() {
        return None;
    }
    let sums: Vec<(f64, usize)> = drives.iter().map(|(_, ds)| (ds.iter().sum(), ds.len())).collect();
    let mut rng = XorShiftRng::seed_from_u64(SEED);
    let mut means: Vec<f64> = (0..RESAMPLES)
        .map(|_| {
            let (mut total, mut count) = (0.0, 0usize);
            for _ in 0..sums.len() {
                let (s, n) = sums[rng.random_range(0..sums.len())];
                total += s;
                count += n;
            }
            total / count as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let quantile = |q: f64| means[((q * RESAMPLES as f64) as usize).min(RESAMPLES - 1)];
    Some(Paired {
        a: a.to_string(),
        b: b.to_string(),
        episodes: diffs.len(),
        drives: drives.len(),
        mean: diffs.iter().sum::<f64>() / diffs.len() as f64,
        lo: quantile(0.025),
        hi: quantile(0.975),
        b_nearer: diffs.iter().filter(|d| **d < -0.01).count(),
        b_farther: diffs.iter().filter(|d| **d > 0.01).count(),
        lane_change_episodes,
        lane_change_part: lane_change_sum / diffs.len() as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn each<'a>(rows: &'a [(&'a str, f64, f64)]) -> Vec<Episode<'a>> {
        rows.iter().map(|&(drive, a, b)| Episode { drive, a: Some(a), b: Some(b), lane_change: false }).collect()
    }

    #[test]
    fn the_drive_is_the_name_before_the_start() {
        assert_eq!(drive_of("USA_US101-2_1_T-1/vehicle-485@10"), "USA_US101-2_1_T-1/vehicle-485");
        assert_eq!(drive_of("log/stream-1f@30"), "log/stream-1f");
        assert_eq!(drive_of("no-start"), "no-start");
        assert_eq!(drive_count(["f/vehicle-1@10", "f/vehicle-2@10", "f/vehicle-1@20", "g/vehicle-1@10"]), 3);
    }

    #[test]
    fn a_constant_shift_is_its_own_interval() {
        let rows: Vec<(&str, f64, f64)> =
            (0..20).map(|i| (["d0", "d1", "d2", "d3"][i % 4], i as f64 * 0.1, i as f64 * 0.1 + 0.25)).collect();
        let p = paired("a", "b", &each(&rows)).expect("episodes");
        assert_eq!((p.episodes, p.drives, p.b_nearer, p.b_farther), (20, 4, 0, 20));
        for x in [p.mean, p.lo, p.hi] {
            assert!((x - 0.25).abs() < 1e-12, "{p:?}");
        }
        assert!(p.decided());
    }

    #[test]
    fn the_interval_resamples_drives_not_episodes() {
        // Two drives, one ten episodes 1 m better, one ten episodes 1 m worse: by episodes the
        // mean's interval would be narrow around 0; by drives a resample is often one drive
        // twice, so the interval reaches ±1 m.
        let mut rows = vec![("up", 0.0, 1.0); 10];
        rows.extend(vec![("down", 1.0, 0.0); 10]);
        let p = paired("a", "b", &each(&rows)).expect("episodes");
        assert_eq!(p.mean, 0.0);
        assert_eq!((p.lo, p.hi), (-1.0, 1.0), "{p:?}");
        assert!(!p.decided());
    }

    #[test]
    fn episodes_without_both_plans_are_left_out_and_the_result_repeats() {
        // The third and fifth, and the one left out, are lane changes.
        let rows: Vec<Episode> = [
            ("d0", Some(1.0), Some(0.5), false),
            ("d0", None, Some(9.0), true),
            ("d1", Some(2.0), Some(1.0), true),
            ("d2", Some(1.0), None, false),
            ("d2", Some(1.5), Some(1.6), true),
        ]
        .into_iter()
        .map(|(drive, a, b, lane_change)| Episode { drive, a, b, lane_change })
        .collect();
        let p = paired("a", "b", &rows).expect("episodes");
        assert_eq!((p.episodes, p.drives, p.b_nearer, p.b_farther), (3, 3, 2, 1));
        assert!((p.mean - (-0.5 - 1.0 + 0.1) / 3.0).abs() < 1e-12);
        assert_eq!(p.lane_change_episodes, 2);
        assert!((p.lane_change_part - (-1.0 + 0.1) / 3.0).abs() < 1e-12, "{p:?}");
        assert!(p.lo <= p.mean && p.mean <= p.hi && p.lo >= -1.0 && p.hi <= 0.1 + 1e-12, "{p:?}");
        assert_eq!(paired("a", "b", &rows), Some(p));
        let none = Episode { drive: "d0", a: None, b: Some(1.0), lane_change: true };
        assert_eq!(paired("a", "b", &[none]), None);
    }
}
