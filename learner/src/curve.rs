//! The training curve: the hinge and the validation L2 at 1, 2, 3 s per epoch, drawn to SVG and
//! PNG. The PNG's text needs a font: DejaVu Sans Mono is embedded (`assets/`, Bitstream Vera
//! licence) so that no system font is needed.

use std::path::Path;

use plotters::prelude::*;

use crate::train::Epoch;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSansMono.ttf");
const FAMILY: &str = "learner-mono";

fn font() -> Result<(), String> {
    static ONCE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).map_err(|_| "the embedded font".to_string())
    })
    .clone()
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    epochs: &[Epoch],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (top, bottom) = root.split_vertically(root.dim_in_pixel().1 / 2);
    let last = epochs.iter().map(|x| x.epoch).max().unwrap_or(1) as f64;
    let first = epochs.iter().map(|x| x.epoch).min().unwrap_or(1) as f64 - 0.5;
    // The hinge falls by orders of magnitude: its log10 on a linear axis keeps every epoch legible.
    let hinge: Vec<(f64, f64)> = epochs.iter().map(|x| (x.epoch as f64, x.loss.max(1e-6).log10())).collect();
    let (lo, hi) = hinge.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let pad = ((hi - lo) * 0.1).max(0.1);
    let epochs_axis = |x: &f64| if (x - x.round()).abs() < 1e-9 { format!("{x:.0}") } else { String::new() };
    // One panel: a caption, epochs across, `y` up, the same mesh.
    let panel = |area: &DrawingArea<DB, plotters::coord::Shift>, caption: String, y: std::ops::Range<f64>| {
        let mut c = ChartBuilder::on(area)
            .caption(caption, (FAMILY, 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(first..last + 0.5, y)
            .map_err(e)?;
        c.configure_mesh()
            .x_desc("epoch")
            .x_label_formatter(&epochs_axis)
            .light_line_style(WHITE)
            .label_style((FAMILY, 12))
            .draw()
            .map_err(e)?;
        Ok::<_, String>(c)
    };
    let mut c = panel(&top, format!("{title}: log10 of the mean hinge per demonstration"), lo - pad..hi + pad)?;
    c.draw_series(LineSeries::new(hinge.clone(), &BLACK)).map_err(e)?;
    c.draw_series(hinge.iter().map(|p| Circle::new(*p, 3, BLACK.filled()))).map_err(e)?;
    let max_l2 = epochs.iter().map(|x| x.validation.l2_3s).fold(0.0f64, f64::max).max(0.5);
    let mut c = panel(&bottom, "validation L2 to the human (m)".into(), 0.0..max_l2 * 1.15)?;
    type Series = (&'static str, RGBColor, fn(&Epoch) -> f64);
    let series: [Series; 3] = [
        ("1 s", BLUE, |x| x.validation.l2_1s),
        ("2 s", GREEN, |x| x.validation.l2_2s),
        ("3 s", RED, |x| x.validation.l2_3s),
    ];
    for (name, colour, f) in series {
        let pts: Vec<(f64, f64)> = epochs.iter().map(|x| (x.epoch as f64, f(x))).collect();
        c.draw_series(LineSeries::new(pts.clone(), colour))
            .map_err(e)?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour));
        c.draw_series(pts.iter().map(|p| Circle::new(*p, 3, colour.filled()))).map_err(e)?;
    }
    c.configure_series_labels()
        .label_font((FAMILY, 12))
        .background_style(WHITE)
        .border_style(BLACK)
        .draw()
        .map_err(e)?;
    root.present().map_err(e)
}

/// Draws the curve of `epochs` to `stem.svg` and `stem.png` (the extensions appended).
pub fn write(stem: &Path, title: &str, epochs: &[Epoch]) -> Result<(), String> {
    font()?;
    let with = |ext: &str| {
        let mut s = stem.as_os_str().to_owned();
        s.push(ext);
        std::path::PathBuf::from(s)
    };
    let svg = with(".svg");
    draw(SVGBackend::new(&svg, (720, 640)).into_drawing_area(), title, epochs)?;
    let png = with(".png");
    draw(BitMapBackend::new(&png, (720, 640)).into_drawing_area(), title, epochs)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::Summary;

    #[test]
    fn a_curve_is_drawn_to_svg_and_png() {
        let epochs: Vec<Epoch> = (1..=3)
            .map(|k| Epoch {
                epoch: k,
                loss: 1000.0 / k as f64,
                imitation_loss: 0.0,
                used: 10,
                skipped: 0,
                seconds: 1.0,
                examples_per_s: 10.0,
                validation: Summary {
                    l2_1s: 0.4,
                    l2_2s: 1.2,
                    l2_3s: 3.0 / k as f64,
                    episodes: 5,
                    ..Summary::default()
                },
            })
            .collect();
        let dir = std::env::temp_dir().join(format!("learner-curve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let stem = dir.join("run.curve");
        write(&stem, "w B+M", &epochs).unwrap();
        let svg = std::fs::read_to_string(dir.join("run.curve.svg")).unwrap();
        assert!(svg.contains("validation L2 to the human") && svg.contains("<polyline"), "{}", &svg[..200]);
        let png = std::fs::read(dir.join("run.curve.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
