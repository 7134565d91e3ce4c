//! swarm's own channel beside Foxglove's well-known ones: a row of
//! `metrics.csv` as JSON (`json` message encoding, `jsonschema` schema
//! encoding), which Foxglove's plots read by field name. The well-known
//! messages are the SDK's ([`super::scene`]).

use serde::Serialize;

/// The schema encoding of a JSON channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// The message encoding of a JSON channel.
pub const MESSAGE_ENCODING: &str = "json";

pub const METRICS: &str = "swarm.Metrics";

/// One row of `metrics.csv`, its columns as fields (`min_distance_m` is left
/// out where the row has none: fewer than two robots).
pub const METRICS_SCHEMA: &str = concat!(
    r#"{"title":"swarm.Metrics","description":"One metric sample of a swarm run (a row of metrics.csv)","type":"object","properties":{"#,
    r#""time_s":{"type":"number"},"robots":{"type":"integer"},"entering":{"type":"number"},"coverage":{"type":"number"},"#,
    r#""uniformity":{"type":"number"},"min_distance_m":{"type":"number"},"contacts":{"type":"integer"},"collisions":{"type":"integer"},"#,
    r#""negotiation_error_m":{"type":"number"},"mean_speed_mps":{"type":"number"}},"#,
    r#""required":["time_s","robots","entering","coverage","uniformity","contacts","collisions","negotiation_error_m","mean_speed_mps"]}"#
);

/// A row of `metrics.csv`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metrics {
    pub time_s: f64,
    pub robots: usize,
    pub entering: f64,
    pub coverage: f64,
    pub uniformity: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_distance_m: Option<f64>,
    pub contacts: usize,
    pub collisions: u64,
    pub negotiation_error_m: f64,
    pub mean_speed_mps: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    /// Where a value does not fit its schema: the value's path, and what.
    #[derive(Debug, thiserror::Error)]
    enum Mismatch {
        #[error("{at}: {v} is none of the schema's constants")]
        NotAConstant { at: String, v: Value },
        #[error("{at}: the schema has no type")]
        Untyped { at: String },
        #[error("{at}: {v} is not of type {ty}")]
        Type { at: String, v: Value, ty: String },
        #[error("{at}: not in the schema")]
        Unknown { at: String },
        #[error("{at}: the required {field} is missing")]
        Missing { at: String, field: String },
    }

    /// Checks `v` against the subset of JSON Schema these use: `type`,
    /// `properties` (no other field allowed), `required`, `items`, `const`
    /// in `oneOf`. Returns what is wrong, with its path.
    fn check(schema: &Value, v: &Value, at: &str) -> Result<(), Mismatch> {
        if let Some(options) = schema.get("oneOf").and_then(Value::as_array) {
            return match options.iter().any(|o| o.get("const") == Some(v)) {
                true => Ok(()),
                false => Err(Mismatch::NotAConstant { at: at.into(), v: v.clone() }),
            };
        }
        let ty = schema["type"].as_str().ok_or_else(|| Mismatch::Untyped { at: at.into() })?;
        let fits = match ty {
            "object" => v.is_object(),
            "array" => v.is_array(),
            "string" => v.is_string(),
            "number" => v.is_number(),
            "integer" => v.is_u64() || v.is_i64(),
            "boolean" => v.is_boolean(),
            _ => false,
        };
        if !fits {
            return Err(Mismatch::Type { at: at.into(), v: v.clone(), ty: ty.into() });
        }
        if let (Some(obj), Some(props)) = (v.as_object(), schema.get("properties")) {
            for (k, item) in obj {
                let sub = props.get(k).ok_or_else(|| Mismatch::Unknown { at: format!("{at}.{k}") })?;
                check(sub, item, &format!("{at}.{k}"))?;
            }
            for r in schema["required"].as_array().into_iter().flatten() {
                let r = r.as_str().unwrap_or_default();
                if !obj.contains_key(r) {
                    return Err(Mismatch::Missing { at: at.into(), field: r.into() });
                }
            }
        }
        if let (Some(arr), Some(items)) = (v.as_array(), schema.get("items")) {
            for (i, item) in arr.iter().enumerate() {
                check(items, item, &format!("{at}[{i}]"))?;
            }
        }
        Ok(())
    }

    fn parsed(text: &str) -> Value {
        serde_json::from_str(text).expect("a schema is JSON")
    }

    #[test]
    fn metric_rows_fit_their_schema() {
        assert_eq!(parsed(METRICS_SCHEMA)["title"], METRICS);
        let row = Metrics {
            time_s: 0.1,
            robots: 3,
            entering: 0.5,
            coverage: 0.25,
            uniformity: 1.0,
            min_distance_m: None,
            contacts: 0,
            collisions: 7,
            negotiation_error_m: 0.0,
            mean_speed_mps: 0.2,
        };
        let with_distance = Metrics { min_distance_m: Some(1.5), ..row.clone() };
        for value in [serde_json::to_value(&row).unwrap(), serde_json::to_value(&with_distance).unwrap()] {
            check(&parsed(METRICS_SCHEMA), &value, "$").unwrap_or_else(|e| panic!("{e}\n{value}"));
        }
        // The checker does find a misfit.
        let mut bad = serde_json::to_value(&row).unwrap();
        bad["robots"] = 1.5.into();
        assert!(check(&parsed(METRICS_SCHEMA), &bad, "$").is_err());
        bad["robots"] = 3.into();
        bad["extra"] = 1.into();
        assert!(check(&parsed(METRICS_SCHEMA), &bad, "$").is_err());
        bad.as_object_mut().unwrap().remove("extra");
        bad.as_object_mut().unwrap().remove("coverage");
        assert!(check(&parsed(METRICS_SCHEMA), &bad, "$").is_err());
    }
}
