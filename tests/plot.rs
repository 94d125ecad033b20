//! Pictures and pivot tables against facts known without the plotter: the PNG header, the
//! viridis end colours, the grey of missing values, the cells' midpoint edges, CSV round trips.

use flexsweep::output::plot::{
    draw_domain_map, draw_heatmap, draw_panels, map_plot_area, render_domain_map_rgb,
    render_heatmap_rgb, write_pivot_csv, Axis, Curve, DomainMap, Heatmap, MapCell, PanelSeries,
    PlotError,
};
use std::path::PathBuf;

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
/// Ends of matplotlib's viridis.
const VIRIDIS_LOW: [u8; 3] = [68, 1, 84];
const VIRIDIS_HIGH: [u8; 3] = [254, 232, 37];

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("plot-tests");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let _ = std::fs::remove_file(&path);
    path
}

/// A non-uniform 3 x 2 grid: x cells span [0.5, 1.5], [1.5, 3], [3, 5]; y cells [0, 20], [20, 40].
fn sample_heatmap() -> Heatmap {
    Heatmap {
        x: Axis::new("vm", "vm [rad/s]", vec![1.0, 2.0, 4.0], false),
        y: Axis::new("t_acc", "t_acc [s]", vec![10.0, 30.0], false),
        z: vec![vec![0.0, 5.0, f64::NAN], vec![2.0, 3.0, 10.0]],
        status: vec![],
        bar_label: "err_max [rad]".into(),
        title: "RF: peak joint error".into(),
        ..Default::default()
    }
}

/// The contents of every `<text>` element of an SVG, trimmed.
fn svg_texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = &t[t.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim().to_string())
        })
        .collect()
}

fn has_text(svg: &str, text: &str) -> bool {
    svg_texts(svg).iter().any(|t| t == text)
}

fn domain_map(x: &[f64], y: &[f64], cells: Vec<Vec<MapCell>>) -> DomainMap {
    DomainMap {
        x: Axis::new("vm", "vm [rad/s]", x.to_vec(), false),
        y: Axis::new("t_acc", "t_acc [s]", y.to_vec(), false),
        cells,
        title: "domains".into(),
        ..Default::default()
    }
}

fn png_size(bytes: &[u8]) -> (u32, u32) {
    let be = |r: std::ops::Range<usize>| u32::from_be_bytes(bytes[r].try_into().unwrap());
    (be(16..20), be(20..24))
}

/// The RGB pixel at data point (x, y), the data ranges being `x_range` and `y_range`: mapped
/// linearly onto `map_plot_area`, y growing upwards.
fn pixel_at(
    rgb: &[u8],
    (width, height): (u32, u32),
    (x_range, y_range): ((f64, f64), (f64, f64)),
    (x, y): (f64, f64),
) -> [u8; 3] {
    let (cols, rows) = map_plot_area(width, height);
    let fx = (x - x_range.0) / (x_range.1 - x_range.0);
    let fy = (y - y_range.0) / (y_range.1 - y_range.0);
    let px = cols.start as f64 + fx * (cols.end - cols.start) as f64;
    let py = rows.end as f64 - fy * (rows.end - rows.start) as f64;
    let i = (py.round() as usize * width as usize + px.round() as usize) * 3;
    [rgb[i], rgb[i + 1], rgb[i + 2]]
}

#[test]
fn pivot_csv_round_trips_exactly() {
    let h = Heatmap {
        x: Axis::new("vm", "vm [rad/s]", vec![0.5, 1.0 / 3.0, 2.25], false),
        y: Axis::new("t_acc", "t_acc [s]", vec![0.1, 1e-17], false),
        z: vec![
            vec![1.0 / 7.0, f64::NAN, -2.5e300],
            vec![0.0, 123456.789, std::f64::consts::PI],
        ],
        ..sample_heatmap()
    };
    let path = scratch("pivot.csv");
    write_pivot_csv(&h, &path).unwrap();
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_path(&path)
        .unwrap();
    let records: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(records.len(), 1 + h.y.values.len());
    let header = &records[0];
    assert_eq!(&header[0], "t_acc\\vm");
    let xs: Vec<f64> = header.iter().skip(1).map(|c| c.parse().unwrap()).collect();
    assert_eq!(xs, h.x.values);
    for (iy, record) in records[1..].iter().enumerate() {
        assert_eq!(record.len(), 1 + h.x.values.len());
        assert_eq!(record[0].parse::<f64>().unwrap(), h.y.values[iy]);
        for (ix, cell) in record.iter().skip(1).enumerate() {
            let z = h.z[iy][ix];
            if z.is_nan() {
                assert_eq!(cell, "", "NaN at row {iy}, column {ix}");
            } else {
                assert_eq!(cell.parse::<f64>().unwrap(), z, "row {iy}, column {ix}");
            }
        }
    }
}

#[test]
fn heatmap_png_is_a_900_by_700_png() {
    let path = scratch("heatmap.png");
    let curve = Curve {
        label: "rigid | semi-elastic".into(),
        points: vec![(1.0, 5.0), (2.0, 20.0), (4.0, 35.0)],
    };
    draw_heatmap(&sample_heatmap(), &[curve], &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes[..8], PNG_SIGNATURE);
    assert_eq!(&bytes[12..16], b"IHDR");
    assert_eq!(png_size(&bytes), (900, 700));
}

#[test]
fn heatmap_cells_take_viridis_ends_grey_and_midpoint_edges() {
    let size = (900, 700);
    let rgb = render_heatmap_rgb(&sample_heatmap(), &[], size.0, size.1).unwrap();
    assert_eq!(rgb.len(), 900 * 700 * 3);
    // Data ranges from the midpoint rule, worked out by hand for this grid.
    let ranges = ((0.5, 5.0), (0.0, 40.0));
    let at = |x, y| pixel_at(&rgb, size, ranges, (x, y));
    let low = at(1.0, 10.0); // z = 0, the minimum
    let high = at(4.0, 30.0); // z = 10, the maximum
    let nan = at(4.0, 10.0);
    assert_ne!(low, high);
    assert_eq!(low, VIRIDIS_LOW);
    assert_eq!(high, VIRIDIS_HIGH);
    assert!(
        nan[0] == nan[1] && nan[1] == nan[2],
        "NaN cell {nan:?} is not grey"
    );
    assert_ne!(nan, [255, 255, 255], "NaN cell must not be blank");
    // The last x cell reaches down to 3 (midpoint of 2 and 4), not to 2.5 as a uniform grid would
    // have it: x = 3.2 is still the z = 10 cell, x = 2.8 the z = 3 one.
    assert_eq!(at(3.2, 30.0), VIRIDIS_HIGH);
    assert_ne!(at(2.8, 30.0), VIRIDIS_HIGH);
    // The lower row ends at y = 20 (midpoint of 10 and 30): y = 18 is still z = 0 at x = 1.
    assert_eq!(at(1.0, 18.0), VIRIDIS_LOW);
    assert_ne!(at(1.0, 22.0), VIRIDIS_LOW);
}

#[test]
fn heatmap_svg_names_metric_unit_and_axes() {
    let path = scratch("heatmap.svg");
    draw_heatmap(&sample_heatmap(), &[], &path).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    for text in [
        "err_max [rad]",
        "vm [rad/s]",
        "t_acc [s]",
        "RF: peak joint error",
    ] {
        assert!(has_text(&svg, text), "SVG lacks {text:?}");
    }
}

#[test]
fn domain_map_shows_three_fixed_colours_and_grey() {
    let size = (900, 700);
    let x = [1.0, 2.0];
    let y = [1.0, 2.0];
    // Cells span [0.5, 1.5] and [1.5, 2.5] on both axes.
    let ranges = ((0.5, 2.5), (0.5, 2.5));
    let render = |cells: Vec<Vec<MapCell>>| {
        render_domain_map_rgb(&domain_map(&x, &y, cells), &[], size).unwrap()
    };
    let first = render(vec![
        vec![MapCell::Domain(0), MapCell::Domain(1)],
        vec![MapCell::Domain(2), MapCell::Invalid],
    ]);
    let at = |rgb: &[u8], x, y| pixel_at(rgb, size, ranges, (x, y));
    let rigid = at(&first, 1.0, 1.0);
    let semi = at(&first, 2.0, 1.0);
    let flexible = at(&first, 1.0, 2.0);
    let invalid = at(&first, 2.0, 2.0);
    assert_ne!(rigid, semi);
    assert_ne!(semi, flexible);
    assert_ne!(rigid, flexible);
    for c in [rigid, semi, flexible] {
        assert!(
            !(c[0] == c[1] && c[1] == c[2]),
            "domain colour {c:?} is grey"
        );
    }
    assert!(invalid[0] == invalid[1] && invalid[1] == invalid[2]);
    assert_ne!(invalid, [255, 255, 255]);
    // Fixed: the same label has the same colour wherever it lies.
    let second = render(vec![
        vec![MapCell::Domain(2), MapCell::Domain(0)],
        vec![MapCell::Domain(1), MapCell::Diverged],
    ]);
    assert_eq!(at(&second, 1.0, 1.0), flexible);
    assert_eq!(at(&second, 2.0, 1.0), rigid);
    assert_eq!(at(&second, 1.0, 2.0), semi);
    // An impossible point and a diverged run are both grey, but not the same grey.
    let diverged = at(&second, 2.0, 2.0);
    assert!(diverged[0] == diverged[1] && diverged[1] == diverged[2]);
    assert_ne!(diverged, invalid);
}

#[test]
fn domain_map_files_and_bad_label() {
    let x = [1.0, 2.0, 3.0];
    let y = [0.1];
    let labels = vec![vec![
        MapCell::Domain(0),
        MapCell::Domain(1),
        MapCell::Domain(2),
    ]];
    let curves = [Curve {
        label: "rigid | semi-elastic".into(),
        points: vec![(1.5, 0.0), (1.5, 0.2)],
    }];
    let png = scratch("domains.png");
    draw_domain_map(&domain_map(&x, &y, labels.clone()), &curves, &png).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(bytes[..8], PNG_SIGNATURE);
    assert_eq!(png_size(&bytes), (900, 700));
    let svg = scratch("domains.svg");
    draw_domain_map(&domain_map(&x, &y, labels), &curves, &svg).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    for name in ["rigid", "semi-elastic", "flexible", "rigid | semi-elastic"] {
        assert!(has_text(&text, name), "SVG lacks {name:?}");
    }
    assert!(
        !svg_texts(&text).iter().any(|t| t.starts_with("impossible")),
        "no invalid point, no invalid entry"
    );

    let bad = vec![vec![
        MapCell::Domain(0),
        MapCell::Domain(3),
        MapCell::Invalid,
    ]];
    let path = scratch("bad-label.png");
    let err = draw_domain_map(&domain_map(&x, &y, bad), &[], &path).unwrap_err();
    assert!(matches!(err, PlotError::Data { .. }), "{err}");
    assert!(err.to_string().contains(&path.display().to_string()));
    assert!(!path.exists());
}

fn panel_series(model: &str, amplitude: f64, flexible_last: bool) -> PanelSeries {
    let t: Vec<f64> = (0..=200).map(|k| k as f64 * 0.01).collect();
    let wave = |f: f64, a: f64| t.iter().map(|t| a * (f * t).sin()).collect::<Vec<f64>>();
    PanelSeries {
        model: model.into(),
        q_ref: vec![wave(1.0, 1.0), wave(1.5, 0.5)],
        q: vec![wave(1.0, 1.0 + amplitude), wave(1.5, 0.5 + amplitude)],
        tau: vec![wave(2.0, 3.0), wave(2.0, 1.0)],
        defl: vec![
            vec![0.0; t.len()],
            if flexible_last {
                wave(20.0, 2e-3)
            } else {
                vec![0.0; t.len()]
            },
        ],
        t,
    }
}

#[test]
fn panels_write_png_and_svg() {
    let series = [
        panel_series("RR", 0.0, false),
        panel_series("RF", 0.02, true),
    ];
    let png = scratch("panels.png");
    draw_panels(&series, "vm = 2 rad/s, t_acc = 0.2 s", &png).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(bytes[..8], PNG_SIGNATURE);
    assert_eq!(png_size(&bytes), (1400, 1000));
    let svg = scratch("panels.svg");
    draw_panels(&series, "vm = 2 rad/s, t_acc = 0.2 s", &svg).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.len() > 1000);
    for name in ["joint torques", "RF link 2", "reference", "deflection [mm]"] {
        assert!(has_text(&text, name), "SVG lacks {name:?}");
    }
    // Link 1 never deflects in either model: it is rigid and left out.
    assert!(!text.contains("link 1"));
    // No series at all still draws four empty panels.
    let empty = scratch("panels-empty.png");
    draw_panels(&[], "empty", &empty).unwrap();
    assert_eq!(std::fs::read(&empty).unwrap()[..8], PNG_SIGNATURE);
}

#[test]
fn unknown_extension_is_an_error_naming_the_file() {
    let path = scratch("heatmap.jpg");
    let shown = path.display().to_string();
    let errors = [
        draw_heatmap(&sample_heatmap(), &[], &path).unwrap_err(),
        draw_domain_map(
            &domain_map(&[1.0], &[1.0], vec![vec![MapCell::Invalid]]),
            &[],
            &path,
        )
        .unwrap_err(),
        draw_panels(&[], "t", &path).unwrap_err(),
    ];
    for err in errors {
        assert!(matches!(err, PlotError::Format { .. }), "{err}");
        assert!(err.to_string().contains(&shown), "{err}");
    }
    assert!(!path.exists());
}

#[test]
fn degenerate_heatmaps_draw_without_panic() {
    let all_nan = Heatmap {
        z: vec![vec![f64::NAN; 3]; 2],
        ..sample_heatmap()
    };
    draw_heatmap(&all_nan, &[], &scratch("all-nan.png")).unwrap();
    let size = (900, 700);
    let rgb = render_heatmap_rgb(&all_nan, &[], size.0, size.1).unwrap();
    let c = pixel_at(&rgb, size, ((0.5, 5.0), (0.0, 40.0)), (2.0, 30.0));
    assert!(c[0] == c[1] && c[1] == c[2] && c != [255, 255, 255]);

    let all_equal = Heatmap {
        z: vec![vec![7.0; 3]; 2],
        ..sample_heatmap()
    };
    draw_heatmap(&all_equal, &[], &scratch("all-equal.svg")).unwrap();

    // One x and one y value: a unit cell around each, [1.5, 2.5] x [2.5, 3.5].
    let single = Heatmap {
        x: Axis::new("vm", "vm", vec![2.0], false),
        y: Axis::new("t_acc", "t_acc", vec![3.0], false),
        z: vec![vec![1.0]],
        ..sample_heatmap()
    };
    let rgb = render_heatmap_rgb(&single, &[], size.0, size.1).unwrap();
    let c = pixel_at(&rgb, size, ((1.5, 2.5), (2.5, 3.5)), (2.0, 3.0));
    assert!(
        !(c[0] == c[1] && c[1] == c[2]),
        "single cell {c:?} not coloured"
    );

    // A curve with a NaN point and values outside the grid.
    let curve = Curve {
        label: "broken".into(),
        points: vec![
            (0.0, f64::NAN),
            (1.0, 1.0),
            (f64::INFINITY, 2.0),
            (2.0, 3.0),
        ],
    };
    draw_heatmap(&sample_heatmap(), &[curve], &scratch("broken-curve.png")).unwrap();

    // Shapes that do not match are errors naming the file, not panics.
    let ragged = Heatmap {
        z: vec![vec![1.0, 2.0, 3.0], vec![1.0]],
        ..sample_heatmap()
    };
    let path = scratch("ragged.png");
    let err = draw_heatmap(&ragged, &[], &path).unwrap_err();
    assert!(
        err.to_string().contains(&path.display().to_string()),
        "{err}"
    );
    let err = write_pivot_csv(&ragged, &scratch("ragged.csv")).unwrap_err();
    assert!(matches!(err, PlotError::Data { .. }), "{err}");
    let empty = Heatmap {
        x: Axis::new("vm", "vm", vec![], false),
        z: vec![vec![], vec![]],
        ..sample_heatmap()
    };
    assert!(draw_heatmap(&empty, &[], &scratch("empty.png")).is_err());
    assert!(render_heatmap_rgb(&sample_heatmap(), &[], 100, 80).is_err());
}

// ---------------------------------------------------------------------------------------
// Boundary curves: marching squares over a label field whose crossings are known by hand.

use flexsweep::output::boundary::{trace, BoundaryCurve, LabelField};

fn field_curves(
    nx: usize,
    labels: &[Option<u8>],
    d_rr: &[f64],
    d_rf: &[f64],
) -> Vec<BoundaryCurve> {
    trace(&LabelField {
        nx,
        ny: labels.len() / nx,
        labels,
        d_rr,
        d_rf,
        eps: 1.0,
    })
}

#[test]
fn a_straight_edge_is_one_polyline_across_the_grid_at_the_interpolated_crossing() {
    // 4 x 3 nodes; d_RR by row: 3.0, 1.5, 0.5 with eps 1: the top row is rigid, the two below
    // flexible (d_RF 5), and d_RR crosses eps half way between rows 1 and 2.
    let (nx, rows) = (4, [3.0, 1.5, 0.5]);
    let d_rr: Vec<f64> = rows.iter().flat_map(|d| [*d; 4]).collect();
    let labels: Vec<Option<u8>> = d_rr
        .iter()
        .map(|d| Some(if *d <= 1.0 { 0 } else { 2 }))
        .collect();
    let curves = field_curves(nx, &labels, &d_rr, &[5.0; 12]);
    assert_eq!(curves.len(), 1, "{curves:?}");
    let c = &curves[0];
    assert_eq!((c.left, c.right, c.closed), (0, 2, false));
    // Rigid (up, +y) on the left: the curve runs towards +x.
    assert_eq!(
        c.points,
        vec![(0.0, 1.5), (1.0, 1.5), (2.0, 1.5), (3.0, 1.5)]
    );
}

#[test]
fn an_island_is_a_closed_loop_with_the_rigid_side_on_its_left() {
    // 3 x 3 nodes, rigid (d_RR 0) around one flexible centre (d_RR 3): each crossing lies a
    // third of the way from the rigid node, 2/3 from the centre.
    let mut d_rr = vec![0.0; 9];
    d_rr[4] = 3.0;
    let mut labels = vec![Some(0); 9];
    labels[4] = Some(2);
    let curves = field_curves(3, &labels, &d_rr, &[5.0; 9]);
    assert_eq!(curves.len(), 1, "{curves:?}");
    let c = &curves[0];
    assert!(c.closed);
    assert_eq!(c.points.len(), 5);
    assert_eq!(c.points[0], c.points[4]);
    for (x, y) in &c.points {
        let r = ((x - 1.0).powi(2) + (y - 1.0).powi(2)).sqrt();
        assert!((r - 2.0 / 3.0).abs() < 1e-9, "({x}, {y}) at {r}");
    }
    // The flexible centre is on the right of every step: the loop runs clockwise.
    let area: f64 = c
        .points
        .windows(2)
        .map(|w| w[0].0 * w[1].1 - w[1].0 * w[0].1)
        .sum();
    assert!(area < 0.0, "signed area {area}");
}

#[test]
fn three_domains_meet_at_the_cell_centre_and_a_missing_verdict_ends_a_curve() {
    // One cell: rigid (0,0), semi-elastic (1,0), flexible at the top. Three curves, one per
    // pair, each ending at the centre (0.5, 0.5).
    let labels = [Some(0), Some(1), Some(2), Some(2)];
    let d_rr = [0.0, 2.0, 2.0, 2.0];
    let d_rf = [0.0, 0.0, 2.0, 2.0];
    let curves = field_curves(2, &labels, &d_rr, &d_rf);
    let mut pairs: Vec<(u8, u8)> = curves.iter().map(|c| (c.left, c.right)).collect();
    pairs.sort();
    assert_eq!(pairs, [(0, 1), (0, 2), (1, 2)]);
    for c in &curves {
        assert_eq!(c.points.len(), 2);
        assert!(c.points.contains(&(0.5, 0.5)), "{c:?}");
    }
    // The straight edge again (d_RR 3 below, 0.5 above: the crossing at y = 0.8), with one
    // node of the flexible row undecided (diverged): no crossing is invented on the edges that
    // touch it, and a cell left with a single crossing draws nothing, so the curve starts in
    // the first cell whose four corners agree with it.
    let d_rr: Vec<f64> = [3.0, 0.5].iter().flat_map(|d| [*d; 4]).collect();
    let mut labels: Vec<Option<u8>> = d_rr
        .iter()
        .map(|d| Some(if *d <= 1.0 { 0 } else { 2 }))
        .collect();
    labels[1] = None;
    let curves = field_curves(4, &labels, &d_rr, &[5.0; 8]);
    assert_eq!(curves.len(), 1, "{curves:?}");
    assert_eq!(curves[0].points, vec![(2.0, 0.8), (3.0, 0.8)]);
}

// ---------------------------------------------------------------------------------------
// Readable pictures: units, ticks, legends, gaps, one-axis profiles.

use flexsweep::output::plot::{
    profile_background, profile_plot_area, render_profile_rgb, Profile, ProfilePanel,
};

/// A `<text>` of an SVG: anchor position, font size, anchor kind and content.
struct SvgText {
    x: f64,
    y: f64,
    size: f64,
    anchor: String,
    /// turned by a transform (the y axis label): its box is not horizontal
    rotated: bool,
    body: String,
}

fn svg_text_boxes(svg: &str) -> Vec<SvgText> {
    let attr = |tag: &str, name: &str| -> Option<String> {
        let start = tag.find(&format!(" {name}=\""))? + name.len() + 3;
        Some(tag[start..start + tag[start..].find('"')?].to_string())
    };
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let tag = &t[..t.find('>')?];
            let body = &t[t.find('>')? + 1..];
            Some(SvgText {
                x: attr(tag, "x")?.parse().ok()?,
                y: attr(tag, "y")?.parse().ok()?,
                size: attr(tag, "font-size")?.parse().ok()?,
                anchor: attr(tag, "text-anchor").unwrap_or_default(),
                rotated: tag.contains("rotate"),
                body: body[..body.find("</text>")?].trim().to_string(),
            })
        })
        .collect()
}

/// An estimate of a text's width in Noto Sans: 0.55 em a character (its mean is about 0.5).
fn est_width(t: &SvgText) -> f64 {
    0.55 * t.size * t.body.chars().count() as f64
}

/// Where a text's box starts and ends horizontally.
fn span(t: &SvgText) -> (f64, f64) {
    let w = est_width(t);
    match t.anchor.as_str() {
        "middle" => (t.x - w / 2.0, t.x + w / 2.0),
        "end" => (t.x - w, t.x),
        _ => (t.x, t.x + w),
    }
}

#[test]
fn log_axes_say_so_and_ticks_neither_collide_nor_print_long_numbers() {
    // The stiffness study's axes: vm linear, E log-spaced over three decades; a stress bar.
    let e: Vec<f64> = (0..16).map(|k| 2e10 * 10f64.powf(k as f64 / 5.0)).collect();
    let vm: Vec<f64> = (0..20).map(|k| 2.7 + 2.5 * k as f64 / 19.0).collect();
    let h = Heatmap {
        x: Axis::new("vm", "vm [rad/s]", vm.clone(), false),
        y: Axis::new("E", "E [Pa], log", e.clone(), true),
        z: e.iter()
            .map(|_| vm.iter().map(|v| 1e9 + 5e8 * v).collect())
            .collect(),
        status: vec![],
        bar_label: "stress_max_1 [Pa]".into(),
        title: "FF link 1 bending stress, max [Pa]".into(),
        ..Default::default()
    };
    let path = scratch("ticks.svg");
    draw_heatmap(&h, &[], &path).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    let texts = svg_text_boxes(&svg);
    for want in ["E [Pa], log", "vm [rad/s]", "1e11", "1e12", "1e13"] {
        assert!(texts.iter().any(|t| t.body == want), "no {want:?}");
    }
    for t in &texts {
        assert!(!t.body.contains("00000"), "a long tick label {:?}", t.body);
    }
    // The x tick labels share one baseline: sorted by x, no two boxes overlap.
    let mut rows: std::collections::BTreeMap<i64, Vec<&SvgText>> = Default::default();
    for t in texts.iter().filter(|t| t.body.parse::<f64>().is_ok()) {
        rows.entry(t.y.round() as i64).or_default().push(t);
    }
    let (_, x_ticks) = rows.iter().max_by_key(|(_, v)| v.len()).unwrap();
    assert!(x_ticks.len() >= 3, "{} x ticks", x_ticks.len());
    let mut spans: Vec<(f64, f64)> = x_ticks.iter().map(|t| span(t)).collect();
    spans.sort_by(|a, b| a.0.total_cmp(&b.0));
    for w in spans.windows(2) {
        assert!(w[0].1 <= w[1].0, "tick labels overlap: {w:?}");
    }
    // Every text lies inside the picture: nothing is cut off at the right.
    for t in texts.iter().filter(|t| !t.rotated) {
        let (a, b) = span(t);
        assert!(a >= 0.0 && b <= 900.0, "{:?} runs from {a} to {b}", t.body);
    }
}

#[test]
fn impossible_and_diverged_points_are_told_apart_and_legends_fit() {
    let size = (900, 700);
    let mut h = sample_heatmap();
    h.z = vec![vec![0.0, f64::NAN, f64::NAN], vec![2.0, 3.0, 10.0]];
    h.status = vec![
        vec![MapCell::Domain(0), MapCell::Invalid, MapCell::Diverged],
        vec![MapCell::Domain(0); 3],
    ];
    let rgb = render_heatmap_rgb(&h, &[], size.0, size.1).unwrap();
    let ranges = ((0.5, 5.0), (0.0, 40.0));
    let (invalid, diverged) = (
        pixel_at(&rgb, size, ranges, (2.0, 10.0)),
        pixel_at(&rgb, size, ranges, (4.0, 10.0)),
    );
    for c in [invalid, diverged] {
        assert!(
            c[0] == c[1] && c[1] == c[2] && c != [255, 255, 255],
            "{c:?}"
        );
    }
    assert_ne!(invalid, diverged);
    let path = scratch("gaps.svg");
    draw_heatmap(&h, &[], &path).unwrap();
    let texts = svg_text_boxes(&std::fs::read_to_string(&path).unwrap());
    for want in [
        "impossible point (not simulated)",
        "diverged (a model ran away)",
    ] {
        assert!(
            texts.iter().any(|t| t.body == want),
            "legend lacks {want:?}"
        );
    }
    // The domain map's side legend wraps its longest entries inside the picture.
    let map = domain_map(
        &[1.0, 2.0],
        &[1.0],
        vec![vec![MapCell::Invalid, MapCell::Diverged]],
    );
    let path = scratch("gaps-map.svg");
    draw_domain_map(&map, &[], &path).unwrap();
    let texts = svg_text_boxes(&std::fs::read_to_string(&path).unwrap());
    assert!(texts.iter().any(|t| t.body.starts_with("impossible")));
    assert!(texts.iter().any(|t| t.body.starts_with("diverged")));
    for t in texts.iter().filter(|t| !t.rotated) {
        let (a, b) = span(t);
        assert!(a >= 0.0 && b <= 900.0, "{:?} runs from {a} to {b}", t.body);
    }
}

#[test]
fn a_profile_shades_each_point_by_its_domain_and_the_band_around_the_truth() {
    // Three points: rigid, impossible, diverged; RR and FF values at the first only.
    let nan = f64::NAN;
    let p = Profile {
        x: Axis::new("vm", "vm [rad/s]", vec![1.0, 2.0, 3.0], false),
        panels: vec![ProfilePanel {
            y_label: "err_pct_1 [%]".into(),
            caption: "joint 1 error, % of travel".into(),
            series: vec![
                ("RR".into(), vec![0.0, nan, nan]),
                ("FF".into(), vec![5.0, nan, nan]),
            ],
        }],
        cells: vec![MapCell::Domain(0), MapCell::Invalid, MapCell::Diverged],
        band: Some(("FF".into(), 1.0)),
        title: "speed domains along vm".into(),
        ..Default::default()
    };
    let rgb = render_profile_rgb(&p).unwrap();
    let (w, _) = flexsweep::output::plot::profile_size(1);
    let (cols, rows) = profile_plot_area(1, 0);
    // Data ranges: x cells [0.5, 3.5]; y the values and band (0 .. 6) padded by 6 %.
    let (y0, y1) = (-0.36, 6.36);
    let at = |x: f64, y: f64| {
        let px = cols.start as f64 + (x - 0.5) / 3.0 * (cols.end - cols.start) as f64;
        let py = rows.end as f64 - (y - y0) / (y1 - y0) * (rows.end - rows.start) as f64;
        let i = (py.round() as usize * w as usize + px.round() as usize) * 3;
        [rgb[i], rgb[i + 1], rgb[i + 2]]
    };
    let background = |c: MapCell| {
        let (r, g, b) = profile_background(c);
        [r, g, b]
    };
    let cells = [MapCell::Domain(0), MapCell::Invalid, MapCell::Diverged];
    for (k, c) in cells.iter().enumerate() {
        assert_eq!(at(0.75 + k as f64, 6.25), background(*c), "point {k}");
    }
    assert_ne!(background(cells[1]), background(cells[2]));
    assert_ne!(background(cells[0]), background(cells[1]));
    // Inside FF +- eps the band darkens the background; outside it does not.
    let inside = at(0.75, 5.6);
    let sum = |c: [u8; 3]| c.iter().map(|v| *v as u32).sum::<u32>();
    assert!(sum(inside) < sum(background(cells[0])), "{inside:?}");
    assert_eq!(at(0.75, 2.5), background(cells[0]));
    let path = scratch("profile.svg");
    flexsweep::output::plot::draw_profile(&p, &path).unwrap();
    let texts = svg_text_boxes(&std::fs::read_to_string(&path).unwrap());
    for want in [
        "FF ± eps (1)",
        "rigid",
        "vm [rad/s]",
        "joint 1 error, % of travel",
    ] {
        assert!(
            texts.iter().any(|t| t.body == want),
            "profile lacks {want:?}"
        );
    }
}

// ---------------------------------------------------------------------------------------
// Points beyond the model's validity: hatched cells.

use flexsweep::output::plot::{hatch_colour, profile_hatch_colour, HATCH_SPACING};

/// The pixels of a square of `half` px either side of (px, py).
fn square(rgb: &[u8], width: u32, (px, py): (i32, i32), half: i32) -> Vec<[u8; 3]> {
    let mut out = vec![];
    for y in py - half..py + half {
        for x in px - half..px + half {
            let i = (y as usize * width as usize + x as usize) * 3;
            out.push([rgb[i], rgb[i + 1], rgb[i + 2]]);
        }
    }
    out
}

/// The most frequent colour among `pixels`.
fn dominant(pixels: &[[u8; 3]]) -> [u8; 3] {
    let mut count: std::collections::BTreeMap<[u8; 3], usize> = Default::default();
    for p in pixels {
        *count.entry(*p).or_default() += 1;
    }
    *count.iter().max_by_key(|(_, n)| **n).unwrap().0
}

/// The share of `pixels` in exactly `colour`.
fn share(pixels: &[[u8; 3]], colour: (u8, u8, u8)) -> f64 {
    let c = [colour.0, colour.1, colour.2];
    pixels.iter().filter(|p| **p == c).count() as f64 / pixels.len() as f64
}

/// The hatching's share of a map cell around (px, py): its fill is the cell's most frequent
/// colour, its hatch the colour `hatch_colour` gives for that fill.
fn hatch_share(rgb: &[u8], width: u32, centre: (i32, i32)) -> f64 {
    let pixels = square(rgb, width, centre, 2 * HATCH_SPACING);
    let fill = dominant(&pixels);
    share(&pixels, hatch_colour((fill[0], fill[1], fill[2])))
}

/// Two diagonals in every `HATCH_SPACING` of a cell: a fifth of its pixels.
const HATCHED: std::ops::Range<f64> = 0.15..0.25;

#[test]
fn cells_beyond_validity_are_hatched_and_the_others_are_not() {
    let size = (900, 700);
    let ranges = ((0.5, 2.5), (0.5, 2.5));
    let centre = |x: f64, y: f64| {
        let (cols, rows) = map_plot_area(size.0, size.1);
        let fx = (x - ranges.0 .0) / (ranges.0 .1 - ranges.0 .0);
        let fy = (y - ranges.1 .0) / (ranges.1 .1 - ranges.1 .0);
        (
            (cols.start as f64 + fx * (cols.end - cols.start) as f64) as i32,
            (rows.end as f64 - fy * (rows.end - rows.start) as f64) as i32,
        )
    };
    let beyond = vec![vec![true, false], vec![false, true]];
    let mut map = domain_map(
        &[1.0, 2.0],
        &[1.0, 2.0],
        vec![
            vec![MapCell::Domain(0), MapCell::Domain(1)],
            vec![MapCell::Domain(2), MapCell::Domain(2)],
        ],
    );
    let plain = render_domain_map_rgb(&map, &[], size).unwrap();
    map.beyond_validity = beyond.clone();
    map.validity_ratio = Some(0.1);
    let rgb = render_domain_map_rgb(&map, &[], size).unwrap();
    for (iy, row) in beyond.iter().enumerate() {
        for (ix, b) in row.iter().enumerate() {
            let c = centre(1.0 + ix as f64, 1.0 + iy as f64);
            let s = hatch_share(&rgb, size.0, c);
            println!("domain map cell ({ix}, {iy}) beyond {b}: hatch share {s:.3}");
            if *b {
                assert!(HATCHED.contains(&s), "{s}");
                // under the hatching, the cell keeps its domain's colour
                let fill = dominant(&square(&rgb, size.0, c, 2 * HATCH_SPACING));
                assert_eq!(
                    fill,
                    dominant(&square(&plain, size.0, c, 2 * HATCH_SPACING))
                );
            } else {
                assert_eq!(s, 0.0);
                assert_eq!(
                    square(&rgb, size.0, c, 2 * HATCH_SPACING),
                    square(&plain, size.0, c, 2 * HATCH_SPACING)
                );
            }
        }
    }
    // The legend says what the hatching means, with the run's threshold.
    let path = scratch("hatched-map.svg");
    draw_domain_map(&map, &[], &path).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    let legend = svg_texts(&svg).join(" ");
    assert!(legend.contains("beyond validity: a"), "{legend}");
    assert!(legend.contains("10 % of"), "{legend}");
    let unmarked = scratch("unhatched-map.svg");
    map.beyond_validity = vec![];
    draw_domain_map(&map, &[], &unmarked).unwrap();
    assert!(!std::fs::read_to_string(&unmarked)
        .unwrap()
        .contains("beyond validity"));

    // A heatmap: over the dark end of viridis the hatching is light, over the bright end dark.
    let mut h = sample_heatmap();
    h.beyond_validity = vec![vec![true, false, false], vec![false, false, true]];
    let rgb = render_heatmap_rgb(&h, &[], size.0, size.1).unwrap();
    let ranges = ((0.5, 5.0), (0.0, 40.0));
    for (x, y, b) in [
        (1.0, 10.0, true),
        (2.0, 10.0, false),
        (2.0, 30.0, false),
        (4.0, 30.0, true),
    ] {
        let (cols, rows) = map_plot_area(size.0, size.1);
        let px = cols.start as f64 + (x - ranges.0 .0) / 4.5 * (cols.end - cols.start) as f64;
        let py = rows.end as f64 - (y - ranges.1 .0) / 40.0 * (rows.end - rows.start) as f64;
        let s = hatch_share(&rgb, size.0, (px as i32, py as i32));
        println!("heatmap cell ({x}, {y}) beyond {b}: hatch share {s:.3}");
        if b {
            assert!(HATCHED.contains(&s), "{s}");
        } else {
            assert_eq!(s, 0.0);
        }
    }
    assert_ne!(hatch_colour((68, 1, 84)), hatch_colour((254, 232, 37)));
}

#[test]
fn a_profile_hatches_the_points_beyond_validity() {
    let p = Profile {
        x: Axis::new("vm", "vm [rad/s]", vec![1.0, 2.0, 3.0], false),
        panels: vec![ProfilePanel {
            y_label: "err_pct_1 [%]".into(),
            caption: "joint 1 error, % of travel".into(),
            series: vec![("FF".into(), vec![0.0, 0.0, 0.0])],
        }],
        cells: vec![MapCell::Domain(0), MapCell::Domain(2), MapCell::Domain(2)],
        band: None,
        title: "speed domains along vm".into(),
        beyond_validity: vec![false, true, false],
        validity_ratio: Some(0.1),
    };
    let rgb = render_profile_rgb(&p).unwrap();
    let (w, _) = flexsweep::output::plot::profile_size(1);
    let (cols, rows) = profile_plot_area(1, 0);
    for (k, b) in p.beyond_validity.iter().enumerate() {
        // x cells [0.5, 3.5]; a square in the upper part of the panel, clear of the line at 0
        let px = cols.start as f64 + (0.5 + k as f64) / 3.0 * (cols.end - cols.start) as f64;
        let py = rows.start + (rows.end - rows.start) / 5;
        let s = share(
            &square(&rgb, w, (px as i32, py), 2 * HATCH_SPACING),
            profile_hatch_colour(),
        );
        println!("profile point {k} beyond {b}: hatch share {s:.3}");
        if *b {
            // one diagonal in every HATCH_SPACING
            assert!((0.07..0.13).contains(&s), "{s}");
        } else {
            assert_eq!(s, 0.0);
        }
    }
}
