//! Reading a scenario file: syntax and type errors name the line and column, invalid values
//! name the field. Never a panic.
use super::{Scenario, builtin, validate};
use std::path::Path;

/// Why a scenario was refused. `Display` is the one-line message the CLI prints.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Io { file: String, reason: String },
    /// TOML syntax or a value of the wrong type or an unknown key.
    #[error("{file}:{line}:{column}: {message}")]
    Syntax { file: String, line: usize, column: usize, message: String },
    /// A value that parses but is not acceptable.
    #[error("{file}: invalid `{field}`: {message}")]
    Invalid { file: String, field: String, message: String },
    /// Neither a built-in name nor an existing file.
    #[error("unknown scenario `{0}`: not a built-in ({1}) and no such file")]
    Unknown(String, String),
}

impl ScenarioError {
    pub fn invalid(file: &str, field: &str, message: impl Into<String>) -> Self {
        ScenarioError::Invalid { file: file.to_string(), field: field.to_string(), message: message.into() }
    }
}

/// Loads a built-in scenario by name, or a file by path.
pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
    if let Some(text) = builtin(name_or_path) {
        return parse_str(text, &format!("scenarios/{name_or_path}.toml"));
    }
    let p = Path::new(name_or_path);
    if p.exists() {
        return parse_str(&read_bounded(p, name_or_path)?, name_or_path);
    }
    let names: Vec<&str> = super::BUILTIN.iter().map(|(n, _)| *n).collect();
    Err(ScenarioError::Unknown(name_or_path.to_string(), names.join(", ")))
}

/// The most a scenario file may hold (bytes): far beyond any layout, and read no further.
pub const MAX_SCENARIO_BYTES: u64 = 4 << 20;

/// The text of the scenario file at `p`, at most [`MAX_SCENARIO_BYTES`] of it.
fn read_bounded(p: &Path, file: &str) -> Result<String, ScenarioError> {
    use std::io::Read;
    let io = |e: std::io::Error| ScenarioError::Io { file: file.to_string(), reason: e.to_string() };
    let mut bytes = Vec::new();
    std::fs::File::open(p).map_err(io)?.take(MAX_SCENARIO_BYTES + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > MAX_SCENARIO_BYTES {
        let reason = format!("larger than {} MiB, the most a scenario may be", MAX_SCENARIO_BYTES >> 20);
        return Err(ScenarioError::Io { file: file.to_string(), reason });
    }
    String::from_utf8(bytes).map_err(|_| ScenarioError::Io { file: file.to_string(), reason: "not UTF-8 text".into() })
}

/// Parses and validates scenario text; `file` names it in error messages.
pub fn parse_str(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
    let scn: Scenario = toml::from_str(text).map_err(|e| {
        let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
        let message = e.message().lines().next().unwrap_or("parse error").trim().to_string();
        ScenarioError::Syntax { file: file.to_string(), line, column, message }
    })?;
    validate::validate(&scn).map_err(|(field, message)| ScenarioError::invalid(file, &field, message))?;
    Ok(scn)
}

fn line_col(text: &str, byte: usize) -> (usize, usize) {
    let byte = byte.min(text.len());
    let before = &text.as_bytes()[..byte];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let col_start = before.iter().rposition(|&b| b == b'\n').map_or(0, |p| p + 1);
    let column = String::from_utf8_lossy(&before[col_start..]).chars().count() + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_col_counts_from_one() {
        assert_eq!(line_col("ab\ncd", 0), (1, 1));
        assert_eq!(line_col("ab\ncd", 4), (2, 2));
    }

    #[test]
    fn syntax_error_names_line_and_column() {
        let text = builtin("paper").unwrap().replacen("k_f = 0.1", "k_f = = 0.1", 1);
        let e = parse_str(&text, "x.toml").unwrap_err();
        let line = text.lines().position(|l| l.contains("k_f = =")).unwrap() + 1;
        match e {
            ScenarioError::Syntax { line: l, .. } => assert_eq!(l, line),
            other => panic!("expected a syntax error, got {other}"),
        }
    }

    #[test]
    fn unknown_key_is_refused_with_position() {
        let text = builtin("paper").unwrap().replacen("k_f = 0.1", "k_f = 0.1\nk_ff = 2", 1);
        let e = parse_str(&text, "x.toml").unwrap_err();
        assert!(matches!(e, ScenarioError::Syntax { .. }), "{e}");
        assert!(e.to_string().contains("k_ff"), "{e}");
    }

    #[test]
    fn every_builtin_parses() {
        for (name, _) in crate::scenario::BUILTIN {
            load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }
}
