//! The commands shown in the README and in docs/ use only subcommands and flags the binary has:
//! a flag renamed or removed in the code breaks this test before it breaks a reader's copy and
//! paste.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

fn help(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
        .args(args)
        .arg("--help")
        .output()
        .unwrap();
    assert!(o.status.success(), "{args:?} --help failed");
    String::from_utf8(o.stdout).unwrap()
}

/// The `--flags` among whitespace-separated `tokens` (`--a=b` and `[--a` read as `--a`).
fn flags<'a>(tokens: impl Iterator<Item = &'a str>) -> BTreeSet<String> {
    tokens
        .map(|t| t.trim_start_matches(['[', '(']))
        .filter(|t| t.starts_with("--") && t.len() > 2)
        .map(|t| {
            t.chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect::<String>()
        })
        .collect()
}

/// The subcommands `reloc-pdr --help` lists.
fn subcommands() -> Vec<String> {
    help(&[])
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|s| *s != "help")
        .map(str::to_owned)
        .collect()
}

/// Every `reloc-pdr SUB ...` in `text` with the flags it passes; a command ends at a backtick, a
/// line end (not one continued by `\`), a comment or a shell separator.
fn commands(text: &str, subs: &[String]) -> Vec<(String, BTreeSet<String>)> {
    let text = text.replace("\\\n", " ");
    let mut out = Vec::new();
    for (at, _) in text.match_indices("reloc-pdr ") {
        let rest = &text[at + "reloc-pdr ".len()..];
        let end = rest
            .find(['`', '\n', '#', ';', '&', '|', ')'])
            .unwrap_or(rest.len());
        let mut tokens = rest[..end].split_whitespace();
        let Some(sub) = tokens.next().filter(|s| subs.iter().any(|k| k == s)) else {
            continue;
        };
        out.push((sub.to_owned(), flags(tokens)));
    }
    out
}

#[test]
fn documented_commands_use_existing_flags() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let subs = subcommands();
    assert!(subs.len() >= 10, "subcommands: {subs:?}");
    let mut known: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut docs = vec![root.join("README.md")];
    let mut in_docs: Vec<_> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    in_docs.sort();
    docs.extend(in_docs);
    let (mut seen, mut wrong) = (0, Vec::new());
    for doc in &docs {
        let text = std::fs::read_to_string(doc).unwrap();
        for (sub, used) in commands(&text, &subs) {
            seen += 1;
            let have = known
                .entry(sub.clone())
                .or_insert_with(|| flags(help(&[&sub]).split_whitespace()));
            for flag in used.difference(have) {
                wrong.push(format!("{}: `reloc-pdr {sub} {flag}`", doc.display()));
            }
        }
    }
    assert!(seen >= 40, "only {seen} commands found in {docs:?}");
    assert!(
        wrong.is_empty(),
        "flags the binary lacks:\n{}",
        wrong.join("\n")
    );
}

#[test]
fn the_command_reader_finds_continued_lines_and_stops_at_comments() {
    let subs = vec!["run".to_owned(), "eval".to_owned()];
    let text = "x `reloc-pdr run --imu a \\\n --out b # --not` and reloc-pdr eval --x=1|--y\n\
                reloc-pdr runner --z";
    let found = commands(text, &subs);
    assert_eq!(found.len(), 2, "{found:?}");
    assert_eq!(found[0].0, "run");
    assert_eq!(
        found[0].1,
        ["--imu", "--out"].map(String::from).into_iter().collect()
    );
    assert_eq!(found[1].1, ["--x"].map(String::from).into_iter().collect());
}
