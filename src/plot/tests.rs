//! Tests of the charts: colours, log axes, gaps, degenerate inputs, ticks, files.

use image::RgbImage;

use super::axes::{compact, log_ticks, padded_range, sanitize};
use super::files::write_png;
use super::*;

fn count(img: &RgbImage, colour: [u8; 3]) -> usize {
    img.pixels().filter(|p| p.0 == colour).count()
}

fn curve(n: usize, f: impl Fn(f64) -> f64) -> Vec<(f64, f64)> {
    (0..n).map(|i| (i as f64, f(i as f64))).collect()
}

fn not_white(img: &RgbImage) -> usize {
    img.pixels().filter(|p| p.0 != [255, 255, 255]).count()
}

#[test]
fn two_series_have_size_both_colours_and_text() {
    let chart = Chart::new("loss", "step", "value")
        .series("train", curve(100, |x| 1.0 / (1.0 + x)))
        .series("val", curve(100, |x| 1.2 / (1.0 + x) + 0.05));
    let img = chart.render(640, 400);
    assert_eq!(img.dimensions(), (640, 400));
    assert!(count(&img, PALETTE[0]) > 50, "first series colour missing");
    assert!(count(&img, PALETTE[1]) > 50, "second series colour missing");
    // The title, ticks and legend are drawn with the embedded font.
    let dark = img
        .pixels()
        .filter(|p| p.0.iter().all(|&c| c < 100) && p.0 != PALETTE[0])
        .count();
    assert!(dark > 200, "no text: {dark} dark pixels");
}

#[test]
fn log_y_over_three_decades() {
    let chart = Chart::new("log", "step", "loss")
        .series("a", curve(200, |x| 10f64.powf(-3.0 * x / 199.0)))
        .log_y(true);
    let img = chart.render(640, 400);
    assert_eq!(img.dimensions(), (640, 400));
    assert!(count(&img, PALETTE[0]) > 50);
}

#[test]
fn non_finite_and_non_positive_points_are_gaps() {
    let mut pts = curve(50, |x| x.sin());
    pts[10].1 = f64::NAN;
    pts[20].0 = f64::INFINITY;
    pts[30].1 = f64::NEG_INFINITY;
    pts.push((f64::NAN, f64::NAN));
    let series = Series::new("s", pts.clone());
    assert_eq!(series.runs(false).len(), 4, "three gaps, four stretches");
    let chart = Chart::new("gaps", "x", "y").series("s", pts);
    assert!(count(&chart.render(320, 200), PALETTE[0]) > 20);
    // On a log axis the negative half of the sine is skipped too.
    let log = chart.log_y(true);
    assert!(count(&log.render(320, 200), PALETTE[0]) > 5);
}

#[test]
fn empty_charts_render_no_data() {
    let nan = Chart::new("nan", "x", "y").series("s", vec![(f64::NAN, 1.0); 3]);
    let negative_log = Chart::new("neg", "x", "y")
        .series("s", curve(5, |x| -x))
        .log_y(true);
    for chart in [
        Chart::new("empty", "x", "y"),
        Chart::default(),
        nan,
        negative_log,
    ] {
        let img = chart.render(640, 400);
        assert_eq!(img.dimensions(), (640, 400));
        assert_eq!(count(&img, PALETTE[0]), 0);
        assert!(not_white(&img) > 10, "no `no data` message");
    }
}

#[test]
fn degenerate_inputs_do_not_panic() {
    let charts = [
        Chart::new("one", "x", "y").series("p", vec![(3.0, 4.0)]),
        Chart::new("const", "x", "y").series("c", curve(10, |_| 2.5)),
        Chart::new("zero", "x", "y").series("z", curve(10, |_| 0.0)),
        Chart::new("const log", "x", "y")
            .series("c", curve(10, |_| 1e-4))
            .log_y(true),
        Chart::new("huge", "x", "y")
            .series("h", vec![(-f64::MAX, f64::MAX), (f64::MAX, -f64::MAX)]),
        Chart::new("tiny", "x", "y").series("t", vec![(0.0, 5e-324), (1e-320, 1e-321)]),
        Chart::new("tiny log", "x", "y")
            .series("t", vec![(0.0, 5e-324), (1.0, f64::MAX)])
            .log_y(true),
        Chart::new("narrow", "x", "y").series("n", vec![(0.0, 1.0), (1.0, 1.0 + 1e-15)]),
        Chart::new("offset", "x", "y").series("o", curve(10, |x| 1e6 + x * 1e-3)),
        Chart::new("many", "x", "y")
            .series("a", curve(3, |x| x))
            .series("", curve(3, |x| x))
            .series("b".repeat(300), curve(3, |x| x)),
        Chart::new("\u{e9}\u{1F600}", "\t\n", "x".repeat(1000)).series("s", curve(5, |x| x)),
    ];
    let mut many = Chart::new("twenty", "x", "y");
    for i in 0..20 {
        many = many.series(format!("s{i}"), curve(10, move |x| x * i as f64));
    }
    for chart in charts.iter().chain([&many]) {
        for (w, h) in [
            (0, 0),
            (1, 1),
            (10, 10),
            (50, 30),
            (200, 120),
            (640, 400),
            (1300, 820),
        ] {
            let img = chart.render(w, h);
            assert_eq!(img.dimensions(), (w, h), "{}", chart.title);
        }
    }
    assert!(
        count(&charts[0].render(640, 400), PALETTE[0]) > 3,
        "single point not drawn"
    );
    assert!(
        count(&charts[1].render(640, 400), PALETTE[0]) > 50,
        "constant series not drawn"
    );
    let figure = Figure {
        charts: Vec::new(),
        columns: 0,
    };
    assert_eq!(figure.render(100, 80).dimensions(), (100, 80));
    let figure = Figure {
        charts: charts.to_vec(),
        columns: 0,
    };
    assert_eq!(
        figure.render(64, 40).dimensions(),
        (64, 40 * charts.len() as u32)
    );
}

#[test]
fn ranges_are_padded_and_finite() {
    assert_eq!(
        padded_range([1.0, 3.0].into_iter(), 0.0, false),
        Some((1.0, 3.0))
    );
    let (lo, hi) = padded_range([2.0, 2.0].into_iter(), 0.05, false).unwrap();
    assert!(lo < 2.0 && hi > 2.0);
    let (lo, hi) = padded_range([1e-3, 1.0].into_iter(), 0.0, true).unwrap();
    assert!((lo - 1e-3).abs() < 1e-12 && (hi - 1.0).abs() < 1e-12);
    let (lo, hi) = padded_range([-1e300, 1e300].into_iter(), 0.05, false).unwrap();
    assert!(lo.is_finite() && hi.is_finite() && lo < hi);
    assert_eq!(padded_range([f64::MAX].into_iter(), 0.05, false), None);
    assert_eq!(padded_range([f64::NAN].into_iter(), 0.05, false), None);
}

#[test]
fn log_ticks_are_one_two_five_and_thinned() {
    assert_eq!(
        log_ticks(0.15, 30.0),
        vec![0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0]
    );
    assert_eq!(log_ticks(1e-3, 1e3).len(), 7);
    assert_eq!(log_ticks(3.5, 8.5), vec![4.0, 5.0, 6.0, 7.0, 8.0]);
    let narrow = log_ticks(10.5, 27.0);
    assert_eq!(narrow.len(), 4, "{narrow:?}");
    assert!(narrow.windows(2).all(|w| w[0] < w[1]) && narrow[0] > 10.5 && narrow[3] < 27.0);
    let wide = log_ticks(1e-100, 1e100);
    assert!((2..=9).contains(&wide.len()), "{wide:?}");
}

#[test]
fn tick_labels_are_compact() {
    assert_eq!(compact(0.0), "0");
    assert_eq!(compact(1500.0), "1500");
    assert_eq!(compact(0.25), "0.25");
    assert_eq!(compact(2.0), "2");
    assert_eq!(compact(1e6), "1e6");
    assert_eq!(compact(-2.5e-5), "-2.5e-5");
    assert_eq!(sanitize("a\tb"), "a b");
    assert_eq!(sanitize(&"x".repeat(200)).chars().count(), 120);
}

#[test]
fn png_and_svg_round_trip() {
    let dir = std::env::temp_dir().join(format!("roamflow-plot-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("f.png");
    let chart = Chart::new("t", "x", "y").series("s", curve(10, |x| x * x));
    let figure = Figure {
        charts: vec![chart.clone(), chart.clone(), chart],
        columns: 2,
    };
    figure.save_png_and_svg(&path).unwrap();
    let img = image::open(&path).unwrap();
    assert_eq!(
        (img.width(), img.height()),
        (2 * PANEL_WIDTH, 2 * PANEL_HEIGHT)
    );
    let svg = std::fs::read_to_string(path.with_extension("svg")).unwrap();
    assert!(
        svg.contains("<svg") && svg.contains("<text"),
        "{}",
        &svg[..200]
    );
    assert!(svg.contains(">\nt\n</text>"), "the title is text");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn save_into_missing_directory_names_the_path() {
    let path = std::env::temp_dir()
        .join(format!("roamflow-plot-missing-{}", std::process::id()))
        .join("out.png");
    let figure = Figure {
        charts: vec![Chart::new("t", "x", "y")],
        columns: 1,
    };
    for err in [
        figure.save_png(&path).unwrap_err(),
        figure.save_svg(&path).unwrap_err(),
    ] {
        assert!(matches!(&err, PlotError::Io { path: p, .. } if *p == path));
        assert!(err.to_string().contains(&*path.to_string_lossy()), "{err}");
    }
}

#[test]
fn zero_sized_image_is_an_encode_error() {
    let path = std::env::temp_dir().join(format!("roamflow-plot-empty-{}.png", std::process::id()));
    let result = write_png(&RgbImage::new(0, 0), &path);
    std::fs::remove_file(&path).ok();
    assert!(
        matches!(result, Err(PlotError::Encode { .. })),
        "{result:?}"
    );
}
