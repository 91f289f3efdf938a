//! The filter module against vectors produced by scipy (`tests/golden/make_golden.py`, whose
//! docstring gives the command; the scipy version is in the JSON). Agreement: 1e-9 relative.

use emgpipe_filter::mean::{numpy_mean, pairwise_sum};
use emgpipe_filter::{
    butter, iirnotch, sosfilt_zi, sosfiltfilt, sosfiltfilt_padded, Band, FilterError, PadType,
    SavitzkyGolay,
};
use serde_json::Value;

const TOLERANCE: f64 = 1e-9;

fn golden() -> Value {
    serde_json::from_str(include_str!("golden/scipy_filters.json")).unwrap()
}

fn band(case: &Value) -> Band {
    let wn = &case["wn"];
    match case["btype"].as_str().unwrap() {
        "lowpass" => Band::Lowpass(wn.as_f64().unwrap()),
        "highpass" => Band::Highpass(wn.as_f64().unwrap()),
        "bandpass" => Band::Bandpass(wn[0].as_f64().unwrap(), wn[1].as_f64().unwrap()),
        "bandstop" => Band::Bandstop(wn[0].as_f64().unwrap(), wn[1].as_f64().unwrap()),
        other => panic!("unknown btype {other}"),
    }
}

fn design(case: &Value) -> Vec<[f64; 6]> {
    butter(
        case["order"].as_u64().unwrap() as usize,
        band(case),
        case["fs"].as_f64().unwrap(),
    )
    .unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// |a − b| ≤ tol·max(|b|, scale): relative, with the vector's own magnitude as the floor for
/// entries that are (near) zero in scipy's output.
fn assert_close(actual: &[f64], expected: &[f64], what: &str) {
    assert_eq!(actual.len(), expected.len(), "{what}: length");
    let scale = expected.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    for (i, (a, e)) in actual.iter().zip(expected).enumerate() {
        let allowed = TOLERANCE * e.abs().max(scale);
        assert!(
            (a - e).abs() <= allowed,
            "{what}[{i}]: {a} vs scipy {e} (|diff| {} > {allowed})",
            (a - e).abs()
        );
    }
}

#[test]
fn butter_sections_equal_scipy() {
    for case in golden()["butter"].as_array().unwrap() {
        let sos = design(case);
        let expected: Vec<Vec<f64>> = case["sos"].as_array().unwrap().iter().map(floats).collect();
        let what = format!(
            "butter({}, {}, {})",
            case["order"], case["wn"], case["btype"]
        );
        assert_eq!(sos.len(), expected.len(), "{what}: number of sections");
        for (k, (row, want)) in sos.iter().zip(&expected).enumerate() {
            assert_close(row, want, &format!("{what} section {k}"));
        }
    }
}

#[test]
fn iirnotch_equals_scipy() {
    for case in golden()["iirnotch"].as_array().unwrap() {
        let s = iirnotch(
            case["f0"].as_f64().unwrap(),
            case["q"].as_f64().unwrap(),
            case["fs"].as_f64().unwrap(),
        )
        .unwrap();
        assert_close(&s[..3], &floats(&case["b"]), "iirnotch b");
        assert_close(&s[3..], &floats(&case["a"]), "iirnotch a");
    }
}

#[test]
fn the_mean_is_numpys_bit_for_bit() {
    let cases = golden();
    let cases = cases["mean"].as_array().unwrap();
    assert!(cases.len() >= 10);
    let mut naive_differs = 0;
    for case in cases {
        let x = floats(&case["x"]);
        let (sum, mean) = (
            case["sum"].as_f64().unwrap(),
            case["mean"].as_f64().unwrap(),
        );
        assert_eq!(
            pairwise_sum(&x).to_bits(),
            sum.to_bits(),
            "sum of {}",
            x.len()
        );
        assert_eq!(
            numpy_mean(&x).to_bits(),
            mean.to_bits(),
            "mean of {}",
            x.len()
        );
        let left_to_right = x.iter().fold(0.0, |s, v| s + v);
        naive_differs += usize::from(left_to_right.to_bits() != sum.to_bits());
    }
    // The check tells summation orders apart: summed left to right, some cases differ.
    assert!(naive_differs > 0);
}

#[test]
fn sosfilt_zi_equals_scipy() {
    for case in golden()["sosfilt_zi"].as_array().unwrap() {
        let zi = sosfilt_zi(&design(case));
        let expected: Vec<f64> = case["zi"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(floats)
            .collect();
        let actual: Vec<f64> = zi.iter().flatten().cloned().collect();
        assert_close(&actual, &expected, "sosfilt_zi");
    }
}

#[test]
fn sosfiltfilt_equals_scipy_including_edge_cases() {
    let cases = golden();
    let cases = cases["sosfiltfilt"].as_array().unwrap();
    assert!(cases.len() >= 10);
    assert!(cases.iter().any(|c| c["padtype"] == "even"));
    for case in cases {
        let padlen = case["padlen"].as_u64().map(|p| p as usize);
        let padtype = match case["padtype"].as_str().unwrap() {
            "odd" => PadType::Odd,
            "even" => PadType::Even,
            "constant" => PadType::Constant,
            other => panic!("unknown padtype {other}"),
        };
        let y = sosfiltfilt_padded(&design(case), &floats(&case["x"]), padlen, padtype).unwrap();
        assert_close(&y, &floats(&case["y"]), case["name"].as_str().unwrap());
    }
}

#[test]
fn savitzky_golay_equals_scipy_savgol_filter_with_interp_edges() {
    let cases = golden();
    let cases = cases["savgol"].as_array().unwrap();
    assert!(cases.len() >= 5);
    for case in cases {
        let u = |k: &str| case[k].as_u64().unwrap() as usize;
        let filter = SavitzkyGolay::new(
            u("window"),
            u("polyorder"),
            u("deriv"),
            case["delta"].as_f64().unwrap(),
        )
        .unwrap();
        let y = filter.apply(&floats(&case["x"])).unwrap();
        let what = format!(
            "savgol window {} order {} deriv {}",
            case["window"], case["polyorder"], case["deriv"]
        );
        assert_close(&y, &floats(&case["y"]), &what);
    }
}

#[test]
fn a_signal_no_longer_than_padlen_is_a_clear_error() {
    let sos = butter(4, Band::Bandpass(20.0, 450.0), 2000.0).unwrap();
    let err = sosfiltfilt(&sos, &[0.0; 27], None).unwrap_err();
    assert_eq!(
        err,
        FilterError::TooShort {
            len: 27,
            padlen: 27
        }
    );
    assert!(err.to_string().contains("27 samples"));
}

#[test]
fn bad_designs_are_refused() {
    assert!(butter(0, Band::Lowpass(6.0), 1000.0).is_err());
    assert!(butter(2, Band::Lowpass(500.0), 1000.0).is_err());
    assert!(butter(2, Band::Bandpass(450.0, 20.0), 2000.0).is_err());
    assert!(butter(2, Band::Highpass(f64::NAN), 2000.0).is_err());
    assert!(iirnotch(50.0, 0.0, 1000.0).is_err());
}
