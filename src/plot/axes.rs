//! Axes and text: padded ranges, log ticks, compact tick labels, sanitized labels.

use super::chart::usable;

/// The axis range of `values` with a margin of `pad` of its span on each side (in
/// log10 space on a log axis); a single value gets a range around it. `None` without a
/// finite value.
pub(super) fn padded_range(
    values: impl Iterator<Item = f64>,
    pad: f64,
    log: bool,
) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        let v = if log { v.log10() } else { v };
        if usable(v) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if lo > hi {
        return None;
    }
    // A log axis shows at most this many decades below its top (plotters' log ticks
    // over hundreds of decades take minutes); lower points fall below the frame.
    const MAX_DECADES: f64 = 60.0;
    if log {
        lo = lo.max(hi - MAX_DECADES);
    }
    let span = hi - lo;
    let least = 1e-9 * lo.abs().max(hi.abs()).max(if log { 1.0 } else { 1e-300 });
    let (lo, hi) = if span > least {
        (lo - pad * span, hi + pad * span)
    } else {
        let half = if log {
            0.5
        } else {
            (0.1 * lo.abs()).max(f64::MIN_POSITIVE.sqrt())
        };
        (lo - half, hi + half)
    };
    Some(if log {
        // Padding must not carry a bound past what f64 holds.
        (10f64.powf(lo.max(-300.0)), 10f64.powf(hi.min(300.0)))
    } else {
        (lo, hi)
    })
}

/// Ticks of a log axis over `[lo, hi]`: 1-2-5 times powers of ten, thinned to at most
/// eight (powers of ten only, then every few of them); every integer multiple inside a
/// single decade.
pub(super) fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let within = |m: &[f64], every: i32| -> Vec<f64> {
        let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        (a..=b)
            .filter(|k| k.rem_euclid(every) == 0)
            .flat_map(|k| m.iter().map(move |&m| m * 10f64.powi(k)))
            .filter(|&v| v >= lo && v <= hi)
            .collect()
    };
    let ticks = within(&[1.0, 2.0, 5.0], 1);
    if ticks.len() < 2 {
        let fine = within(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0], 1);
        if fine.len() >= 2 {
            return fine;
        }
        // Narrower still: four steps evenly spaced in log, at two significant digits.
        return (1..=4)
            .map(|i| {
                let v = lo * (hi / lo).powf(f64::from(i) / 5.0);
                let unit = 10f64.powi(v.log10().floor() as i32 - 1);
                (v / unit).round() * unit
            })
            .collect();
    }
    if ticks.len() <= 8 {
        return ticks;
    }
    let decades = within(&[1.0], 1);
    if decades.len() <= 8 {
        return decades;
    }
    within(&[1.0], decades.len().div_ceil(8) as i32)
}

/// A short tick label: up to four significant digits, scientific outside 1e-3..1e5.
pub(super) fn compact(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let text = format!("{v:.1e}");
        return text.replace(".0e", "e");
    }
    let digits = (3 - a.log10().floor() as i32).clamp(0, 6) as usize;
    let text = format!("{v:.digits$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// Text as one line of printable characters, at most 120 of them.
pub(super) fn sanitize(text: &str) -> String {
    let flat: String = text
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    if flat.chars().count() > 120 {
        flat.chars().take(117).chain("...".chars()).collect()
    } else {
        flat
    }
}
