//! The experiment-file loader never panics: arbitrary bytes and randomly
//! mutated valid files give either a configuration or an error.

use ccrl_cli::config::ExperimentConfig;
use proptest::prelude::*;

const VALID: &str = include_str!("../../experiments/car_following_ccac_90.ron");

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,400}") {
        let _ = ExperimentConfig::parse(&text, "fuzz.ron");
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = ExperimentConfig::parse(&String::from_utf8_lossy(&bytes), "fuzz.ron");
    }

    /// Up to four edits (delete, insert, replace a span) of the shipped file.
    #[test]
    fn mutated_valid_files_never_panic(
        edits in proptest::collection::vec((0usize..4000, 0usize..12, "[-0-9a-zA-Z_.,:()\\[\\] ]{0,8}"), 1..5)
    ) {
        let mut text: Vec<char> = VALID.chars().collect();
        for (at, len, insert) in edits {
            let at = at % (text.len() + 1);
            let end = (at + len).min(text.len());
            text.splice(at..end, insert.chars());
        }
        let text: String = text.into_iter().collect();
        let _ = ExperimentConfig::parse(&text, "fuzz.ron");
    }
}

#[test]
fn the_shipped_experiments_parse() {
    for file in ["car_following_ccac_90.ron", "car_following_ccac_999.ron"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments").join(file);
        let c = ExperimentConfig::load(&path).unwrap();
        assert_eq!(c.evaluation.trajectories, 100_000);
    }
}
