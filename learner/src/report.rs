//! The paper's tables as Markdown: Table I/III (L2 to the human, comfort, progress, behaviour)
//! and Table II/IV (overlap with the recorded traffic).

use crate::compare::Paired;
use crate::metrics::Summary;

/// The tables of `rows` and `pairs`, titled with what they were computed on (`splits`, e.g.
/// "test split").
pub fn markdown(rows: &[Summary], pairs: &[Paired], splits: &str) -> String {
    let mut s = format!(
        "Table I — {splits}: mean L2 to the human (m), mean |jerk| (m/s³), mean |lateral acceleration| \
         (m/s²), speed over the limit (km/h), progress in 3 s (m), behaviour differing from the human's (%)\n\n\
         | method | episodes | L2 1 s | L2 2 s | L2 3 s | L2 3 s median | jerk | lat. acc. | speed over | progress | behaviour differs |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        s += &format!(
            "| {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.3} | {:.3} | {:.2} | {:.1} | {:.1} |\n",
            r.method,
            r.episodes,
            r.l2_1s,
            r.l2_2s,
            r.l2_3s,
            r.l2_3s_median,
            r.jerk,
            r.lateral_acceleration,
            r.speed_violation_kmh,
            r.progress,
            r.behaviour_differs
        );
    }
    s += &format!(
        "\nTable II — {splits}: episodes whose plan overlaps another road user's recorded footprint within \
         1, 2, 3 s (%)\n\n| method | 1 s | 2 s | 3 s |\n|---|---|---|---|\n"
    );
    for r in rows {
        s += &format!("| {} | {:.1} | {:.1} | {:.1} |\n", r.method, r.overlap_1s, r.overlap_2s, r.overlap_3s);
    }
    if !pairs.is_empty() {
        s += &format!(
            "\nPaired differences — {splits}: L2 at 3 s of the second row minus the first's over the episodes \
             both planned (m), with a 95 % interval from {} resamples of the drives (a vehicle's episodes are \
             resampled together); \"decided\" where the interval leaves out 0\n\n\
             | first | second | episodes | drives | second − first | 95 % interval | nearer / farther | decided | of it, where the human changes lanes |\n\
             |---|---|---|---|---|---|---|---|---|\n",
            crate::compare::RESAMPLES
        );
        for p in pairs {
            s += &format!(
                "| {} | {} | {} | {} | {} | [{}, {}] | {} / {} | {} | {} ({} episodes) |\n",
                p.a,
                p.b,
                p.episodes,
                p.drives,
                metres(p.mean),
                metres(p.lo),
                metres(p.hi),
                p.b_nearer,
                p.b_farther,
                if p.decided() { "yes" } else { "no" },
                metres(p.lane_change_part),
                p.lane_change_episodes
            );
        }
    }
    s
}

/// A signed difference in metres to the millimetre; one too small for that in two significant
/// digits, so that a decided difference never reads "+0.000" and a tiny one never "-0.000".
fn metres(x: f64) -> String {
    if x == 0.0 {
        "+0.000".into()
    } else if x.abs() >= 0.0005 {
        format!("{x:+.3}")
    } else {
        format!("{x:+.1e}")
    }
}

#[cfg(test)]
mod tests {
    use super::metres;

    #[test]
    fn differences_too_small_for_millimetres_keep_their_sign_and_size() {
        assert_eq!(metres(0.1114), "+0.111");
        assert_eq!(metres(-0.0291), "-0.029");
        assert_eq!(metres(0.0), "+0.000");
        assert_eq!(metres(-0.0), "+0.000");
        assert_eq!(metres(0.00012), "+1.2e-4");
        assert_eq!(metres(-0.00004), "-4.0e-5");
    }
}
