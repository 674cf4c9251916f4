//! Reading back the CSV `mimic record` writes ([`crate::cmd::record::csv_header`]): columns
//! are found by name, so columns added later do not break old readers.

use std::path::Path;

use mimic_shm_schema::ExecState;

use super::replay::State;

/// The columns a replay needs.
const REQUIRED: [&str; 12] = [
    "sim_time",
    "state",
    "q1",
    "q2",
    "q3",
    "q4",
    "q5",
    "q6",
    "q7",
    "gripper_width_m",
    "actual_x",
    "phase",
];

/// Reads a recording into states in time order. Errors name the file, the line and the column.
pub fn read(path: &Path) -> anyhow::Result<Vec<State>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("reading recording {}: {e}", path.display()))?;
    parse(&text).map_err(|e| anyhow::anyhow!("recording {}: {e}", path.display()))
}

/// Parses the text of a recording (see [`read`]).
pub fn parse(text: &str) -> Result<Vec<State>, String> {
    let mut lines = text.lines().enumerate();
    let (_, header) = lines.next().ok_or("empty file (no header line)")?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let col = |name: &str| cols.iter().position(|c| *c == name);
    let missing: Vec<&str> = REQUIRED
        .iter()
        .copied()
        .filter(|c| col(c).is_none())
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "line 1: not a `mimic record` CSV: missing column(s) {}",
            missing.join(", ")
        ));
    }
    let idx = |name: &str| col(name).unwrap_or(usize::MAX);
    let q_idx: Vec<usize> = (1..=7).map(|i| idx(&format!("q{i}"))).collect();
    let pos = |pre: &str| -> Option<[usize; 3]> {
        Some([
            col(&format!("{pre}_x"))?,
            col(&format!("{pre}_y"))?,
            col(&format!("{pre}_z"))?,
        ])
    };
    let actual = pos("actual").ok_or("line 1: missing column actual_y or actual_z")?;
    let target = pos("target");
    let (t_i, state_i, phase_i, grip_i) = (
        idx("sim_time"),
        idx("state"),
        idx("phase"),
        idx("gripper_width_m"),
    );
    let executing = ExecState::Executing.name();
    let mut states: Vec<State> = Vec::new();
    for (n, line) in lines {
        let line_no = n + 1;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != cols.len() {
            return Err(format!(
                "line {line_no}: {} fields, the header has {}",
                f.len(),
                cols.len()
            ));
        }
        let num = |i: usize| -> Result<f64, String> {
            let v: f64 = f[i].trim().parse().map_err(|_| {
                format!(
                    "line {line_no}, column {}: {:?} is not a number",
                    cols[i], f[i]
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!(
                    "line {line_no}, column {}: {v} is not finite",
                    cols[i]
                ))
            }
        };
        let t = num(t_i)?;
        if let Some(prev) = states.last() {
            if t < prev.t {
                return Err(format!(
                    "line {line_no}: sim_time {t} goes back from {} (rows must be in time order)",
                    prev.t
                ));
            }
        }
        let mut q = [0.0; 7];
        for (k, &i) in q_idx.iter().enumerate() {
            q[k] = num(i)?;
        }
        let is_executing = f[state_i].trim() == executing;
        let xyz = |c: [usize; 3]| -> Result<[f64; 3], String> {
            Ok([num(c[0])?, num(c[1])?, num(c[2])?])
        };
        states.push(State {
            t,
            q,
            gripper_width_m: num(grip_i)?,
            object: None,
            tcp: xyz(actual)?,
            target: match (is_executing, target) {
                (true, Some(c)) => Some(xyz(c)?),
                _ => None,
            },
            phase: if is_executing {
                Some(num(phase_i)?)
            } else {
                None
            },
        });
    }
    if states.is_empty() {
        return Err("no samples after the header".into());
    }
    Ok(states)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cmd::record::csv_header;

    fn row(t: f64, state: &str) -> String {
        let n = csv_header().split(',').count();
        let mut f = vec!["0".to_string(); n];
        let cols: Vec<String> = csv_header().split(',').map(String::from).collect();
        let at = |name: &str| cols.iter().position(|c| c == name).unwrap();
        f[at("sim_time")] = t.to_string();
        f[at("state")] = state.to_string();
        f[at("q4")] = "-2.3".into();
        f[at("actual_z")] = "0.25".into();
        f.join(",")
    }

    #[test]
    fn reads_what_mimic_record_writes() {
        let exec = ExecState::Executing.name();
        let text = format!(
            "{}\n{}\n{}\n",
            csv_header(),
            row(0.0, "idle"),
            row(0.001, exec)
        );
        let s = parse(&text).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].q[3], -2.3);
        assert_eq!(s[1].tcp[2], 0.25);
        assert!(s[0].target.is_none() && s[1].target.is_some());
    }

    #[test]
    fn bad_input_names_line_and_column() {
        let text = format!(
            "{}\n{}\n",
            csv_header(),
            row(0.0, "idle").replacen("-2.3", "abc", 1)
        );
        let e = parse(&text).unwrap_err();
        assert!(e.contains("line 2") && e.contains("q4"), "{e}");
        let e = parse("tick,sim_time\n1,0\n").unwrap_err();
        assert!(e.contains("missing column") && e.contains("q1"), "{e}");
        let text = format!(
            "{}\n{}\n{}\n",
            csv_header(),
            row(1.0, "idle"),
            row(0.5, "idle")
        );
        assert!(parse(&text).unwrap_err().contains("goes back"));
    }
}
