//! Property tests of the skill-file decoder: any text given to `SkillFile::from_json_str_named`
//! gives a skill that validates and converts, or an error that names the origin, never a panic.
//!
//! Inputs start from a valid skill file and get characters replaced, inserted or deleted, numbers
//! swapped for extreme or non-finite ones, and arrays shortened. `./x test` runs the default
//! number of cases; `./x fuzz` sets `PROPTEST_CASES` much higher.

use mimic_promp::skill::{Placement, Provenance, SkillFile};
use mimic_promp::{Demo, FitOptions, ProMp};
use nalgebra::{DMatrix, UnitQuaternion};
use proptest::prelude::*;

fn valid_json() -> String {
    let demos: Vec<Demo> = (0..3)
        .map(|k| {
            let y = DMatrix::from_fn(40, 3, |r, c| ((r + 3 * c + k) as f64 * 0.1).sin() * 0.05);
            Demo::uniform(y).unwrap()
        })
        .collect();
    let fit = FitOptions {
        n_basis: 4,
        ..FitOptions::default()
    };
    let p = ProMp::fit(&demos, &fit).unwrap();
    let s = SkillFile::from_promp(
        "fuzz",
        &p,
        2.0,
        &UnitQuaternion::identity(),
        Placement::default(),
        Provenance::default(),
    );
    s.to_json_string().unwrap()
}

/// One edit of the text.
#[derive(Debug, Clone)]
enum Edit {
    Replace(f64, String),
    Insert(f64, String),
    Delete(f64, usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    let token = prop_oneof![
        Just("NaN".to_string()),
        Just("-1e309".to_string()),
        Just("1e308".to_string()),
        Just("-0".to_string()),
        Just("0".to_string()),
        Just("999999999999".to_string()),
        Just("\"\"".to_string()),
        Just("[]".to_string()),
        Just("null".to_string()),
        Just("{".to_string()),
        Just("]".to_string()),
        Just("\"place\"".to_string()),
        Just("\"../x\"".to_string()),
        "[ -~]{0,6}",
    ];
    prop_oneof![
        (0.0..1.0f64, token.clone()).prop_map(|(a, t)| Edit::Replace(a, t)),
        (0.0..1.0f64, token).prop_map(|(a, t)| Edit::Insert(a, t)),
        (0.0..1.0f64, 1usize..40).prop_map(|(a, n)| Edit::Delete(a, n)),
    ]
}

fn boundary(s: &str, at: f64) -> usize {
    let mut i = ((s.len() as f64) * at) as usize;
    while i > 0 && !s.is_char_boundary(i) {
        i -= 1;
    }
    i.min(s.len())
}

fn apply(mut s: String, edits: &[Edit]) -> String {
    for e in edits {
        match e {
            Edit::Replace(at, t) => {
                // Replace the number or word that starts here.
                let i = boundary(&s, *at);
                let end = s[i..]
                    .find([',', '\n', ']', '}'])
                    .map_or(s.len(), |k| i + k);
                s.replace_range(i..end, t);
            }
            Edit::Insert(at, t) => {
                let i = boundary(&s, *at);
                s.insert_str(i, t);
            }
            Edit::Delete(at, n) => {
                let i = boundary(&s, *at);
                let mut end = (i + n).min(s.len());
                while !s.is_char_boundary(end) {
                    end += 1;
                }
                s.replace_range(i..end, "");
            }
        }
    }
    s
}

proptest! {
    #[test]
    fn mutated_skill_files_never_panic(edits in prop::collection::vec(edit(), 1..6)) {
        let text = apply(valid_json(), &edits);
        match SkillFile::from_json_str_named(&text, "fuzz.json") {
            Ok(s) => {
                // What parses must validate and convert to a usable ProMP.
                prop_assert!(s.validate().is_ok());
                let p = s.to_promp();
                prop_assert!(p.is_ok(), "{:?}", p.err());
                let p = p.unwrap();
                let m = p.mean_at(0.5);
                prop_assert!(m.iter().all(|v| v.is_finite()));
            }
            Err(e) => prop_assert!(e.to_string().contains("fuzz.json"), "{e}"),
        }
    }

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,200}") {
        prop_assert!(SkillFile::from_json_str_named(&text, "any.json").is_err());
    }
}

#[test]
fn the_unmutated_file_is_accepted() {
    assert!(SkillFile::from_json_str_named(&valid_json(), "fuzz.json").is_ok());
}
