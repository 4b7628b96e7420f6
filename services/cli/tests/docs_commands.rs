//! Every `bilateral` command shown in a shell block of README.md and docs/*.md parses: its
//! arguments are accepted by the command-line parser, and `--help` of the subcommand it uses
//! exits 0. A renamed option or subcommand breaks this test instead of the manual.
//!
//! Needs the full operator's command (`--features full`, as the test command builds it).
#![cfg(feature = "full")]

use clap::{CommandFactory, Parser};
use std::path::{Path, PathBuf};
use std::process::Command;

fn pages() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut pages = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("docs/ exists")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    docs.sort();
    pages.extend(docs);
    pages
}

/// The `bilateral` command lines in the ```sh blocks of `text`: each line's commands (split at
/// `&&`, comments dropped) that run the `bilateral` binary, as their arguments after it.
fn commands(text: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut in_sh = false;
    for line in text.lines() {
        let trimmed = line.trim();
        if trimmed.starts_with("```") {
            in_sh = !in_sh && (trimmed == "```sh" || trimmed == "```bash");
            continue;
        }
        if !in_sh {
            continue;
        }
        let code = trimmed.split(" #").next().unwrap_or("");
        for part in code.split("&&") {
            let words: Vec<&str> = part.split_whitespace().collect();
            // The binary, not the user of `sudo -u bilateral`.
            let binary = |i: usize| {
                let w = words[i];
                (w == "bilateral" || w.ends_with("/bilateral")) && (i == 0 || words[i - 1] != "-u")
            };
            if let Some(i) = (0..words.len()).find(|&i| binary(i)) {
                out.push(words[i + 1..].iter().map(|w| w.to_string()).collect());
            }
        }
    }
    out
}

/// The subcommand path of `args` (`["bench", "ipc"]`), by clap's own tree.
fn subcommand_path(args: &[String]) -> Vec<String> {
    let mut cmd = cli::Cli::command();
    let mut path = Vec::new();
    for a in args {
        if a.starts_with('-') {
            // Global options take a value: skip it as well.
            continue;
        }
        match cmd.find_subcommand(a) {
            Some(sub) => {
                path.push(a.clone());
                cmd = sub.clone();
            }
            None => break,
        }
    }
    path
}

#[test]
fn every_command_in_the_readme_and_docs_parses() {
    let mut checked = 0;
    let mut helps = std::collections::BTreeSet::new();
    for page in pages() {
        let text = std::fs::read_to_string(&page).unwrap();
        for args in commands(&text) {
            let line = format!("bilateral {}", args.join(" "));
            let parsed = cli::Cli::try_parse_from(
                std::iter::once("bilateral".to_owned()).chain(args.clone()),
            );
            if let Err(e) = parsed {
                panic!("{}: `{line}` does not parse:\n{e}", page.display());
            }
            helps.insert(subcommand_path(&args));
            checked += 1;
        }
    }
    assert!(
        checked >= 15,
        "only {checked} commands found: is the extraction broken?"
    );
    for path in helps {
        let status = Command::new(env!("CARGO_BIN_EXE_bilateral"))
            .args(&path)
            .arg("--help")
            .stdout(std::process::Stdio::null())
            .status()
            .unwrap();
        assert!(
            status.success(),
            "bilateral {} --help: {status}",
            path.join(" ")
        );
    }
}

#[test]
fn the_extraction_finds_commands_after_sudo_and_paths() {
    let text = "```sh\nbash deploy/setup.sh && ./target/release/bilateral up --seconds 8   # run\nsudo -u bilateral /opt/bilateral/bin/bilateral status\n```\n```\nbilateral not-a-shell-block\n```\n";
    let found = commands(text);
    assert_eq!(
        found,
        vec![
            vec!["up".to_owned(), "--seconds".into(), "8".into()],
            vec!["status".to_owned()]
        ]
    );
}

/// The files a command line reads (the values of `--config` and `--model` that name a file, not
/// a model kind), less those an earlier line of the same page writes (`--out`).
fn files_read(lines: &[Vec<String>]) -> Vec<String> {
    let mut written = std::collections::BTreeSet::new();
    let mut read = Vec::new();
    for args in lines {
        for w in args.windows(2) {
            let (flag, value) = (w[0].as_str(), &w[1]);
            let names_a_file = value.contains('/') || value.contains('.');
            if (flag == "--config" || flag == "--model") && names_a_file && !written.contains(value)
            {
                read.push(value.clone());
            }
        }
        for w in args.windows(2).filter(|w| w[0] == "--out") {
            written.insert(w[1].clone());
        }
    }
    read
}

#[test]
fn every_file_a_readme_command_reads_is_in_the_repository() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let text = std::fs::read_to_string(root.join("README.md")).unwrap();
    let read = files_read(&commands(&text));
    assert!(
        read.iter().any(|f| f.ends_with(".onnx")),
        "no model file found in the README's commands: is the extraction broken? {read:?}"
    );
    for f in &read {
        assert!(
            root.join(f).is_file(),
            "README.md: a command reads `{f}`, which a fresh clone does not have"
        );
    }
}

#[test]
fn files_written_before_are_not_asked_of_the_clone_and_model_kinds_are_not_files() {
    let line = |s: &str| s.split_whitespace().map(String::from).collect::<Vec<_>>();
    let read = files_read(&[
        line("--config bench.toml bench ipc"),
        line("train --model 2 --data data/ --out m2.onnx"),
        line("eval --model m2.onnx"),
        line("eval --model models/model2.onnx"),
    ]);
    assert_eq!(read, vec!["bench.toml", "models/model2.onnx"]);
}
