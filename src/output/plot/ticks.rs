//! Axis ticks chosen here rather than by plotters, so that labels never collide and never print
//! "3500000000.0": 1-2-5 steps, decades on log axes, as many as fit.

use super::{text, Fault, TICK_FONT};
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;

/// Tick positions (in drawn coordinates) and their labels along one axis.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Ticks {
    pub(super) at: Vec<f64>,
    pub(super) labels: Vec<String>,
}

/// Steps 1, 2, 5 x 10^k, from fine to coarse, around a range of width `span`.
pub(super) fn nice_steps(span: f64) -> Vec<f64> {
    let k0 = span.log10().floor() as i32 - 3;
    (k0..k0 + 6)
        .flat_map(|k| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(k)))
        .collect()
}

/// A number at the precision a tick step asks for: "0.25", "40", "3.5e9", "2e-5", never
/// "-0" or "3500000000.0".
pub(super) fn tick_text(v: f64, step: f64) -> String {
    if v.abs() < step * 1e-6 {
        return "0".into();
    }
    let k = step.log10().floor() as i32;
    let magnitude = v.abs().log10().floor() as i32;
    if magnitude >= 5 || magnitude <= -4 {
        let digits = (magnitude - k).clamp(0, 6) as usize;
        let s = format!("{v:.digits$e}");
        // "3.50e9" -> "3.5e9"
        match s.split_once('e') {
            Some((m, e)) if m.contains('.') => {
                format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.'))
            }
            _ => s,
        }
    } else {
        let decimals = (-k).max(0) as usize;
        format!("{v:.decimals$}")
    }
}

/// A positive value at three significant digits, as an axis of log10 values labels it.
pub(super) fn log_tick_text(log10_value: f64) -> String {
    let v = 10f64.powf(log10_value);
    let magnitude = v.log10().floor() as i32;
    let step = 10f64.powi(magnitude - 2);
    let rounded = (v / step).round() * step;
    trim_decimals(&tick_text(rounded, step))
}

/// "0.250" -> "0.25", "2.0e10" -> "2e10", "40" stays.
pub(super) fn trim_decimals(s: &str) -> String {
    let (m, e) = match s.split_once('e') {
        Some((m, e)) => (m, Some(e)),
        None => (s, None),
    };
    let m = if m.contains('.') {
        m.trim_end_matches('0').trim_end_matches('.')
    } else {
        m
    };
    match e {
        Some(e) => format!("{m}e{e}"),
        None => m.to_string(),
    }
}

/// Linear ticks over `lo..hi` with the finest 1-2-5 step that leaves at most `max` ticks.
pub(super) fn linear_ticks(lo: f64, hi: f64, max: usize) -> Ticks {
    let span = hi - lo;
    if !(span > 0.0 && span.is_finite()) {
        return Ticks {
            at: vec![lo],
            labels: vec![tick_text(lo, lo.abs().max(1.0))],
        };
    }
    for step in nice_steps(span) {
        let first = (lo / step).ceil() as i64;
        let last = (hi / step).floor() as i64;
        if last - first < max as i64 {
            let at: Vec<f64> = (first..=last).map(|i| i as f64 * step).collect();
            let labels = at.iter().map(|v| tick_text(*v, step)).collect();
            return Ticks { at, labels };
        }
    }
    Ticks {
        at: vec![lo, hi],
        labels: vec![tick_text(lo, span), tick_text(hi, span)],
    }
}

/// Ticks of an axis drawn in log10 over `lo..hi`: every decade (or every 2nd, 5th, ...), with
/// 2 and 5 in between when few decades fit; labels are the values themselves.
pub(super) fn log_ticks(lo: f64, hi: f64, max: usize) -> Ticks {
    let label = |at: Vec<f64>| Ticks {
        labels: at.iter().map(|v| log_tick_text(*v)).collect(),
        at,
    };
    let decades: Vec<f64> = ((lo.ceil() as i64)..=(hi.floor() as i64))
        .map(|k| k as f64)
        .collect();
    let with_between: Vec<f64> = ((lo.floor() as i64)..=(hi.ceil() as i64))
        .flat_map(|k| [1.0f64, 2.0, 5.0].map(|m| k as f64 + m.log10()))
        .filter(|v| *v >= lo - 1e-9 && *v <= hi + 1e-9)
        .collect();
    if with_between.len() <= max && decades.len() < 3 && with_between.len() >= 2 {
        return label(with_between);
    }
    if decades.len() >= 2 {
        for every in [1, 2, 5, 10, 20, 50] {
            let picked: Vec<f64> = decades
                .iter()
                .copied()
                .filter(|k| (*k as i64).rem_euclid(every) == 0)
                .collect();
            if picked.len() <= max && !picked.is_empty() {
                return label(picked);
            }
        }
    }
    // Less than a decade: linear ticks in log space, labelled with their values.
    let lin = linear_ticks(lo, hi, max);
    label(lin.at)
}

/// The ticks of one axis whose labels, in `style`, fit `pixels` without touching: as many as
/// fit, at most 12.
pub(super) fn fitted_ticks<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    range: &Range<f64>,
    log: bool,
    pixels: i32,
    vertical: bool,
) -> Result<Ticks, Fault> {
    let style = text(TICK_FONT);
    let mut max = 12;
    loop {
        let ticks = if log {
            log_ticks(range.start, range.end, max)
        } else {
            linear_ticks(range.start, range.end, max)
        };
        if max <= 2 {
            return Ok(ticks);
        }
        let span = range.end - range.start;
        let px = |v: f64| (v - range.start) / span * pixels as f64;
        let mut sizes = vec![];
        for l in &ticks.labels {
            let (w, h) = area.estimate_text_size(l, &style)?;
            sizes.push(if vertical { h as f64 } else { w as f64 });
        }
        let fits = ticks.at.windows(2).zip(sizes.windows(2)).all(|(a, s)| {
            let gap = if vertical { 10.0 } else { 16.0 };
            px(a[1]) - px(a[0]) >= (s[0] + s[1]) / 2.0 + gap
        });
        if fits {
            return Ok(ticks);
        }
        max -= 1;
    }
}

/// Label of a drawn-coordinate value `v` from the ticks (the key points are exactly these).
pub(super) fn label_of(ticks: &Ticks, v: f64) -> String {
    ticks
        .at
        .iter()
        .position(|a| (a - v).abs() <= 1e-9 * (1.0 + a.abs()))
        .map(|i| ticks.labels[i].clone())
        .unwrap_or_default()
}

/// An f64 axis whose ticks are exactly the given positions, so that [`fitted_ticks`] decides
/// them (plotters' own choice can collide). Labels come from a formatter, never from `Debug`.
pub(super) struct TickedAxis {
    inner: RangedCoordf64,
    ticks: Vec<f64>,
}

pub(super) fn ticked(range: &Range<f64>, ticks: &Ticks) -> TickedAxis {
    TickedAxis {
        inner: range.clone().into(),
        ticks: ticks.at.clone(),
    }
}

impl Ranged for TickedAxis {
    type ValueType = f64;
    type FormatOption = DefaultFormatting;

    fn range(&self) -> Range<f64> {
        self.inner.range()
    }

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, _hint: Hint) -> Vec<f64> {
        self.ticks.clone()
    }
}
