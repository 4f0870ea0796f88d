//! The torch-free checkpoint converters from the outside, `scripts/xfeat_to_onnx.py` and
//! `scripts/lighterglue_to_onnx.py` (which reuses the first's checkpoint reader): a conversion
//! of the wheel's checkpoint reproduces the model in `.deps/models/` byte for byte, and bad
//! checkpoints give a clear error, exit status 1 and no output file.
//!
//! Needs what `scripts/setup.sh` installs: `.deps/onnx-venv` and the wheel's checkpoints in
//! `.deps/models/`.
//! Without them the test skips when `RELOC_PDR_SHARED` is unset (a bare `cargo test`) and
//! fails when it is set (CI, where setup has run).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("core/ has a parent")
        .to_path_buf()
}

/// The venv's python and the wheel's checkpoint, or `None` (skip) outside CI.
fn setup_files() -> Option<(PathBuf, PathBuf)> {
    let root = repo_root();
    let python = root.join(".deps/onnx-venv/bin/python");
    let checkpoint = root.join(".deps/models/xfeat.pt");
    if python.is_file() && checkpoint.is_file() {
        return Some((python, checkpoint));
    }
    let msg = format!(
        "{} or {} is missing: run scripts/setup.sh",
        python.display(),
        checkpoint.display()
    );
    assert!(std::env::var_os("RELOC_PDR_SHARED").is_none(), "{msg}");
    eprintln!("skipping the converter test: {msg}");
    None
}

/// A converter script: its name (also the prefix of its errors) and the model setup makes.
#[derive(Clone, Copy)]
struct Converter {
    script: &'static str,
    model: &'static str,
}

const XFEAT: Converter = Converter {
    script: "xfeat_to_onnx",
    model: "xfeat.onnx",
};

const LIGHTERGLUE: Converter = Converter {
    script: "lighterglue_to_onnx",
    model: "lighterglue.onnx",
};

fn run_converter(c: Converter, python: &Path, checkpoint: &Path, out: &Path) -> Output {
    Command::new(python)
        .arg(repo_root().join(format!("scripts/{}.py", c.script)))
        .arg("--checkpoint")
        .arg(checkpoint)
        .arg("--out")
        .arg(out)
        .output()
        .expect("run the converter")
}

/// Runs python code (building a bad checkpoint) with `args` as sys.argv[1:].
fn python_run(python: &Path, code: &str, args: &[&Path]) {
    let status = Command::new(python)
        .arg("-c")
        .arg(code)
        .args(args)
        .status()
        .expect("run python");
    assert!(status.success(), "python helper failed: {code}");
}

/// The converter must refuse `checkpoint` with exit 1, an error naming it and `expected`, and
/// leave nothing in the output directory.
fn assert_refused(python: &Path, checkpoint: &Path, expected: &str) {
    assert_refused_by(XFEAT, python, checkpoint, expected);
}

fn assert_refused_by(c: Converter, python: &Path, checkpoint: &Path, expected: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("models").join(c.model);
    let result = run_converter(c, python, checkpoint, &out);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert_eq!(
        result.status.code(),
        Some(1),
        "{}: expected exit 1, stderr: {stderr}",
        checkpoint.display()
    );
    assert!(
        stderr.contains(&format!("{}: error:", c.script))
            && stderr.contains(&checkpoint.display().to_string())
            && stderr.contains(expected),
        "{}: expected an error naming the file and '{expected}', got: {stderr}",
        checkpoint.display()
    );
    assert!(
        !stderr.contains("Traceback"),
        "a traceback instead of a clear error: {stderr}"
    );
    let left: Vec<_> = std::fs::read_dir(dir.path().join("models"))
        .map(|d| d.map(|e| e.unwrap().file_name()).collect())
        .unwrap_or_default();
    assert!(
        left.is_empty(),
        "files left behind after a failure: {left:?}"
    );
}

/// Converting `checkpoint` with `c` gives the model setup installed, byte for byte.
fn assert_reproduces_setup_model(c: Converter, python: &Path, checkpoint: &Path) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join(c.model);
    let result = run_converter(c, python, checkpoint, &out);
    assert!(
        result.status.success(),
        "{} failed: {}",
        c.script,
        String::from_utf8_lossy(&result.stderr)
    );
    let ours = std::fs::read(&out).unwrap();
    let installed = repo_root().join(".deps/models").join(c.model);
    let installed = std::fs::read(&installed)
        .unwrap_or_else(|e| panic!("{}: {e}: run scripts/setup.sh", installed.display()));
    assert!(
        ours == installed,
        "the output of {} differs from .deps/models/{}: the conversion is not deterministic, \
         or the converter changed since scripts/setup.sh last ran (run it again)",
        c.script,
        c.model
    );
}

#[test]
fn converting_the_wheel_checkpoint_reproduces_the_setup_model() {
    let Some((python, checkpoint)) = setup_files() else {
        return;
    };
    assert_reproduces_setup_model(XFEAT, &python, &checkpoint);
}

#[test]
fn lighterglue_conversion_reproduces_the_setup_model_and_refuses_other_checkpoints() {
    let Some((python, xfeat)) = setup_files() else {
        return;
    };
    let checkpoint = repo_root().join(".deps/models/xfeat-lighterglue.pt");
    assert_reproduces_setup_model(LIGHTERGLUE, &python, &checkpoint);
    assert_refused_by(
        LIGHTERGLUE,
        &python,
        &xfeat,
        "not a checkpoint of LighterGlue",
    );
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("text.pt");
    std::fs::write(&text, "not a checkpoint\n").unwrap();
    assert_refused_by(LIGHTERGLUE, &python, &text, "not a PyTorch zip checkpoint");
}

#[test]
fn bad_checkpoints_are_refused_with_a_clear_error() {
    let Some((python, checkpoint)) = setup_files() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();

    assert_refused(&python, &d.join("absent.pt"), "no such file");

    let text = d.join("text.pt");
    std::fs::write(&text, "not a checkpoint\n").unwrap();
    assert_refused(&python, &text, "not a PyTorch zip checkpoint");

    let bytes = std::fs::read(&checkpoint).unwrap();
    let truncated = d.join("truncated.pt");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    assert_refused(&python, &truncated, "not a PyTorch zip checkpoint");

    // One flipped byte inside a tensor's storage: the zip CRC catches it.
    let mut flipped = bytes.clone();
    let at = bytes.len() / 2;
    flipped[at] ^= 0xff;
    let corrupt = d.join("corrupt.pt");
    std::fs::write(&corrupt, &flipped).unwrap();
    assert_refused(&python, &corrupt, "corrupt checkpoint");

    let no_pickle = d.join("no_pickle.pt");
    python_run(
        &python,
        "import sys, zipfile\n\
         with zipfile.ZipFile(sys.argv[1], 'w') as z: z.writestr('archive/version', '3')",
        &[&no_pickle],
    );
    assert_refused(&python, &no_pickle, "data.pkl");

    // A pickle that would run a command if loaded with a plain Unpickler: refused, not run.
    let evil = d.join("evil.pt");
    let marker = d.join("executed");
    python_run(
        &python,
        "import os, pickle, sys, zipfile\n\
         class Evil:\n\
         \x20   def __reduce__(self): return (os.system, ('touch ' + sys.argv[2],))\n\
         with zipfile.ZipFile(sys.argv[1], 'w') as z:\n\
         \x20   z.writestr('archive/data.pkl', pickle.dumps({'x': Evil()}, protocol=2))",
        &[&evil, &marker],
    );
    assert_refused(&python, &evil, "unexpected object");
    assert!(
        !marker.exists(),
        "the converter executed code from the pickle"
    );

    // A valid PyTorch state dict of another network (the wheel's LighterGlue matcher).
    let lighterglue = repo_root().join(".deps/models/xfeat-lighterglue.pt");
    if lighterglue.is_file() {
        assert_refused(&python, &lighterglue, "not a checkpoint of XFeat");
    }
}

/// Python that writes PyTorch-format checkpoints by hand (no torch: stand-ins pickle under
/// torch's global names). One 6-float storage is shared by a contiguous [2,3] tensor, its
/// transposed view [3,2] (strides (1,3)) and a scalar at offset 4: the reader must return
/// every value. A second file has a [2,2] view at offset 2 with strides (3,1), which reads
/// element 6 of 6: it must be refused.
const HAND_MADE_CHECKPOINTS: &str = r#"
import collections, io, pickle, sys, types, zipfile
import numpy as np
sys.path.insert(0, sys.argv[1])
import xfeat_to_onnx as conv

torch = types.ModuleType("torch"); utils = types.ModuleType("torch._utils")
sys.modules["torch"], sys.modules["torch._utils"] = torch, utils
def _rebuild_tensor_v2(*args): pass
_rebuild_tensor_v2.__module__ = "torch._utils"; utils._rebuild_tensor_v2 = _rebuild_tensor_v2
class FloatStorage: pass
FloatStorage.__module__ = "torch"; torch.FloatStorage = FloatStorage
class Tensor:
    def __init__(self, *args): self.args = args
    def __reduce__(self): return (_rebuild_tensor_v2, self.args)
class Pickler(pickle.Pickler):
    def persistent_id(self, obj):
        return obj if isinstance(obj, tuple) and obj[:1] == ("storage",) else None

def write(path, **tensors):
    buf = io.BytesIO(); Pickler(buf, protocol=2).dump(collections.OrderedDict(tensors))
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("hand/data.pkl", buf.getvalue())
        z.writestr("hand/data/0", np.arange(6, dtype="<f4").tobytes())

storage = ("storage", FloatStorage, "0", "cpu", 6)
hooks = collections.OrderedDict()
good, bad = sys.argv[2] + "/good.pt", sys.argv[2] + "/bad.pt"
write(good, a=Tensor(storage, 0, (2, 3), (3, 1), False, hooks),
      b=Tensor(storage, 0, (3, 2), (1, 3), False, hooks),
      c=Tensor(storage, 4, (), (), False, hooks))
r = conv.load_state_dict(good)
assert r["a"].tolist() == [[0, 1, 2], [3, 4, 5]], r["a"]
assert r["b"].tolist() == [[0, 3], [1, 4], [2, 5]], r["b"]
assert r["c"].shape == () and float(r["c"]) == 4.0, r["c"]

write(bad, d=Tensor(storage, 2, (2, 2), (3, 1), False, hooks))
try:
    conv.load_state_dict(bad)
    raise SystemExit("an overrunning tensor was accepted")
except conv.CheckpointError as e:
    assert "overruns its storage" in str(e), e
"#;

#[test]
fn hand_made_checkpoint_layouts_are_read_exactly() {
    let Some((python, _)) = setup_files() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let scripts = repo_root().join("scripts");
    python_run(&python, HAND_MADE_CHECKPOINTS, &[&scripts, dir.path()]);
}
