//! Configuration case files: every file in `config/valid/` loads; every file in
//! `config/invalid/` is refused with an error about the dotted key given on its first line
//! (`# expect: KEY`), naming the key and the file, parse-level errors (unknown key, wrong type)
//! included.

use shared::Config;
use std::path::{Path, PathBuf};

fn cases(kind: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(kind);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no case files in {}", dir.display());
    files
}

#[test]
fn valid_files_load() {
    for file in cases("valid") {
        Config::load(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    }
}

#[test]
fn the_defaults_file_is_the_built_in_defaults() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/valid/defaults.toml");
    assert_eq!(Config::load(&file).unwrap(), Config::default());
}

#[test]
fn invalid_files_are_refused_naming_the_key() {
    let mut kinds = 0;
    for file in cases("invalid") {
        let text = std::fs::read_to_string(&file).unwrap();
        let key = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{}: first line must be `# expect: KEY`", file.display()))
            .trim()
            .to_owned();
        let err = Config::load(&file).expect_err(&format!("{} was accepted", file.display()));
        let message = err.to_string();
        assert_eq!(
            err.key(),
            Some(key.as_str()),
            "{}: error is not about `{key}`: {message}",
            file.display()
        );
        assert!(
            message.contains(&format!("`{key}`")),
            "{}: message does not name `{key}`: {message}",
            file.display()
        );
        assert!(
            message.contains(&file.display().to_string()),
            "{}: message does not name the file: {message}",
            file.display()
        );
        kinds += 1;
    }
    assert!(kinds >= 3);
}
