//! Shared by the real-time tests.

/// The metric fields the controller reports (`pkm rt`'s `tracking`), as `pkm simulate` names
/// them in `summary.json`: every field of `TrackingReport` but its window, span and record
/// rate, so that the comparisons grow with the report.
pub fn controller_fields() -> Vec<String> {
    let v = serde_json::to_value(pkm_rt::TrackingReport::default()).unwrap();
    let fields: Vec<String> = v
        .as_object()
        .unwrap()
        .keys()
        .filter(|k| !matches!(k.as_str(), "window_s" | "span_s" | "record_rate_hz"))
        .cloned()
        .collect();
    assert!(fields.len() >= 10, "{fields:?}");
    fields
}
