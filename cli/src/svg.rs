//! SVG pictures of a planning cycle: road, obstacles with predictions, all candidates faintly,
//! the behaviour stage's choice, the refined trajectory and the human's.

use std::fmt::Write;

use ipc_types::{EgoState, Snapshot};

pub struct Picture<'a> {
    pub snapshot: &'a Snapshot,
    pub candidates: Vec<Vec<EgoState>>,
    pub chosen: &'a [EgoState],
    /// The trajectory stage's answer, when it ran.
    pub refined: Option<&'a [EgoState]>,
    pub human: Option<&'a [EgoState]>,
    pub title: String,
}

impl Picture<'_> {
    pub fn render(&self) -> String {
        let s = self.snapshot;
        let e = s.ego;
        // View: 40 m behind to 160 m ahead of the SDV, rotated so it drives to the right.
        let (c, sn) = (e.theta.cos(), e.theta.sin());
        let tf = |x: f64, y: f64| {
            let (dx, dy) = (x - e.x, y - e.y);
            let (u, v) = (dx * c + dy * sn, -dx * sn + dy * c);
            ((u + 40.0) * 6.0, (30.0 - v) * 6.0)
        };
        let (w, h) = (1200.0, 360.0);
        let mut o = String::new();
        let _ = writeln!(
            o,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif">"#
        );
        let _ = writeln!(o, r##"<rect width="{w}" height="{h}" fill="#f4f4f0"/>"##);
        let poly = |o: &mut String, pts: &[(f64, f64)], style: &str| {
            let p: Vec<String> = pts.iter().map(|&(x, y)| format!("{:.1},{:.1}", tf(x, y).0, tf(x, y).1)).collect();
            let _ = writeln!(o, r#"<polyline points="{}" {style}/>"#, p.join(" "));
        };
        for lane in s.lanes.as_slice() {
            let pts: Vec<(f64, f64)> = lane.centre.as_slice().iter().map(|p| (p.x, p.y)).collect();
            let wpx = lane.width * 6.0;
            poly(&mut o, &pts, &format!(r##"fill="none" stroke="#d8d8d0" stroke-width="{wpx:.1}""##));
            poly(&mut o, &pts, r##"fill="none" stroke="#ffffff" stroke-width="1" stroke-dasharray="6 6""##);
            if lane.ends == 1 {
                let _ = writeln!(o, "<!-- lane ends -->");
            }
        }
        for cw in s.crosswalks.as_slice() {
            let mut pts: Vec<(f64, f64)> = cw.corners.iter().map(|p| (p.x, p.y)).collect();
            pts.push(pts[0]);
            poly(&mut o, &pts, r##"fill="#fff3b0" stroke="#c8a800""##);
        }
        for sl in s.stop_lines.as_slice() {
            if let Some(l) = s.lanes.as_slice().get(sl.lane as usize)
                && let Some((x, y, th)) = along(l.centre.as_slice(), sl.s)
            {
                let hw = l.width / 2.0;
                let col = if sl.signal == ipc_types::NO_SIGNAL { "#b00" } else { "#e00" };
                poly(
                    &mut o,
                    &[(x - hw * th.sin(), y + hw * th.cos()), (x + hw * th.sin(), y - hw * th.cos())],
                    &format!(r#"stroke="{col}" stroke-width="4""#),
                );
            }
        }
        for cand in &self.candidates {
            let pts: Vec<(f64, f64)> = cand.iter().map(|p| (p.x, p.y)).collect();
            poly(&mut o, &pts, r##"fill="none" stroke="#6a8caf" stroke-opacity="0.12" stroke-width="1""##);
        }
        for ob in s.obstacles.as_slice() {
            for mode in ob.modes.as_slice() {
                let pts: Vec<(f64, f64)> = mode.states.as_slice().iter().map(|p| (p.x, p.y)).collect();
                let op = 0.3 + 0.7 * mode.probability;
                poly(
                    &mut o,
                    &pts,
                    &format!(
                        r##"fill="none" stroke="#d9822b" stroke-opacity="{op:.2}" stroke-width="1.5" stroke-dasharray="3 3""##
                    ),
                );
                let poses = mode.states.as_slice().iter().map(|st| (st.x, st.y, st.theta));
                footprints(&mut o, &tf, poses, (ob.length, ob.width), "#d9822b", 0.15);
            }
        }
        if let Some(hm) = self.human {
            let pts: Vec<(f64, f64)> = hm.iter().map(|p| (p.x, p.y)).collect();
            poly(&mut o, &pts, r##"fill="none" stroke="#2a9d3a" stroke-width="2.5" stroke-dasharray="8 4""##);
        }
        let pts: Vec<(f64, f64)> = self.chosen.iter().map(|p| (p.x, p.y)).collect();
        let final_traj = self.refined.unwrap_or(self.chosen);
        if self.refined.is_some() {
            // τ* under the refined trajectory, lighter and dashed.
            poly(&mut o, &pts, r##"fill="none" stroke="#7fa7e0" stroke-width="3" stroke-dasharray="10 5""##);
        }
        let pts: Vec<(f64, f64)> = final_traj.iter().map(|p| (p.x, p.y)).collect();
        poly(&mut o, &pts, r##"fill="none" stroke="#1f4e9e" stroke-width="2.5""##);
        let poses = final_traj.iter().map(|st| (st.x, st.y, st.theta));
        footprints(&mut o, &tf, poses, (s.ego_length, s.ego_width), "#1f4e9e", 0.2);
        let _ = writeln!(o, r##"<text x="10" y="20" font-size="14" fill="#222">{}</text>"##, esc(&self.title));
        let _ = writeln!(
            o,
            r##"<text x="10" y="{}" font-size="11" fill="#555">blue: planned (refined) · light blue dashed: behaviour stage's choice · faint: all candidates · orange: obstacles and predictions · green dashed: human · grid 6 px/m</text>"##,
            h - 10.0
        );
        o.push_str("</svg>\n");
        o
    }
}

/// A footprint every second along a trajectory; the first (now) drawn solid.
fn footprints(
    o: &mut String,
    tf: &dyn Fn(f64, f64) -> (f64, f64),
    poses: impl Iterator<Item = (f64, f64, f64)>,
    (l, w): (f64, f64),
    col: &str,
    later: f64,
) {
    for (k, pose) in poses.enumerate().step_by(10) {
        rect(o, tf, pose, l, w, col, if k == 0 { 0.9 } else { later });
    }
}

fn rect(
    o: &mut String,
    tf: &dyn Fn(f64, f64) -> (f64, f64),
    (x, y, th): (f64, f64, f64),
    l: f64,
    w: f64,
    col: &str,
    op: f64,
) {
    let (c, s) = (th.cos(), th.sin());
    let pts: Vec<String> = [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)]
        .iter()
        .map(|&(a, b)| {
            let (px, py) = (x + a * l / 2.0 * c - b * w / 2.0 * s, y + a * l / 2.0 * s + b * w / 2.0 * c);
            let (u, v) = tf(px, py);
            format!("{u:.1},{v:.1}")
        })
        .collect();
    let _ = writeln!(
        o,
        r#"<polygon points="{}" fill="{col}" fill-opacity="{op:.2}" stroke="{col}" stroke-opacity="{:.2}"/>"#,
        pts.join(" "),
        (op * 2.0).min(1.0)
    );
}

fn along(pts: &[ipc_types::Point2], s: f64) -> Option<(f64, f64, f64)> {
    let mut acc = 0.0;
    for w in pts.windows(2) {
        let len = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
        if acc + len >= s && len > 0.0 {
            let u = (s - acc) / len;
            return Some((
                w[0].x + u * (w[1].x - w[0].x),
                w[0].y + u * (w[1].y - w[0].y),
                (w[1].y - w[0].y).atan2(w[1].x - w[0].x),
            ));
        }
        acc += len;
    }
    None
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}
