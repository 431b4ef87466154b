"""The include resolver and bundler (sgbake.glsl.bundle), on real files in a temporary root."""

from __future__ import annotations

from pathlib import Path

import pytest

from sgbake.errors import InputError, UsageError
from sgbake.glsl import bundle as bundle_mod
from sgbake.glsl.bundle import bundle, bundle_source, resolve, runtime_root

ROOT = Path(__file__).resolve().parents[2]


def _tree(tmp_path, files: dict) -> Path:
    for name, text in files.items():
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return tmp_path


def test_runtime_root_is_the_checkout_runtime():
    root = runtime_root()
    assert root == (ROOT / "runtime_glsl").resolve()
    assert (root / "sgbake" / "sg.glsl").is_file()
    assert (root / "sgbake.glsl").is_file()


def test_include_once_and_order(tmp_path):
    root = _tree(tmp_path, {
        "a.glsl": 'float a;\n#include "lib/c.glsl"\nfloat a2;\n',
        "b.glsl": '#include "lib/c.glsl"\nfloat b;\n',
        "lib/c.glsl": "float c;\n",
        "top.glsl": '#include "a.glsl"\n#include "b.glsl"\n#include "a.glsl"\nfloat top;\n',
    })
    out = resolve("top.glsl", root=root)
    decls = [ln for ln in out.text.splitlines() if ln.startswith("float")]
    # c comes where a first includes it, and only once; a is not repeated.
    assert decls == ["float a;", "float c;", "float a2;", "float b;", "float top;"]
    assert out.files == ["top.glsl", "a.glsl", "lib/c.glsl", "b.glsl"]
    # The line map points each output line back at its file and line.
    idx = out.text.splitlines().index("float a2;")
    assert out.origins[idx] == ("a.glsl", 3)


def test_several_entries_share_include_once(tmp_path):
    root = _tree(tmp_path, {"x.glsl": '#include "c.glsl"\nfloat x;\n', "y.glsl": '#include "c.glsl"\n',
                            "c.glsl": "float c;\n"})
    text = bundle(["x.glsl", "y.glsl"], "450", root=root)
    assert text.count("float c;") == 1


def test_cycle_is_an_error_naming_the_chain(tmp_path):
    root = _tree(tmp_path, {"a.glsl": '#include "b.glsl"\n', "b.glsl": '#include "c.glsl"\n',
                            "c.glsl": '#include "a.glsl"\n'})
    with pytest.raises(InputError, match=r"include cycle: a\.glsl -> b\.glsl -> c\.glsl -> a\.glsl"):
        resolve("a.glsl", root=root)


def test_self_include_is_a_cycle(tmp_path):
    root = _tree(tmp_path, {"a.glsl": '#include "a.glsl"\n'})
    with pytest.raises(InputError, match="include cycle"):
        resolve("a.glsl", root=root)


def test_missing_include_names_file_and_line(tmp_path):
    root = _tree(tmp_path, {"a.glsl": 'float a;\n\n#include "nope/missing.glsl"\n'})
    with pytest.raises(InputError) as info:
        resolve("a.glsl", root=root)
    message = str(info.value)
    assert "a.glsl" in message and "line 3" in message and "nope/missing.glsl" in message
    assert "\n" not in message


def test_missing_entry(tmp_path):
    with pytest.raises(InputError, match="not found"):
        resolve("absent.glsl", root=tmp_path)


def test_version_in_a_runtime_file_is_rejected(tmp_path):
    root = _tree(tmp_path, {"a.glsl": "#version 450 core\nfloat a;\n"})
    with pytest.raises(InputError, match="#version"):
        resolve("a.glsl", root=root)


@pytest.mark.parametrize("profile,first", [("330", "#version 330 core"), ("450", "#version 450 core"),
                                           ("es300", "#version 300 es")])
def test_profile_headers(tmp_path, profile, first):
    root = _tree(tmp_path, {"a.glsl": "float a;\n"})
    text = bundle("a.glsl", profile, root=root, defines={"SGBAKE_X": 3, "SGBAKE_FLAG": None})
    lines = text.splitlines()
    assert lines[0] == first
    if profile == "es300":
        assert "precision highp float;" in lines and "precision highp int;" in lines
        assert "precision highp sampler2DArray;" in lines
    else:
        assert not any(ln.startswith("precision") for ln in lines)
    # defines come after the header and before the sources
    assert lines.index("#define SGBAKE_X 3") < lines.index("float a;")
    assert "#define SGBAKE_FLAG" in lines


def test_bad_profile_and_define():
    with pytest.raises(UsageError, match="profile"):
        bundle("sgbake.glsl", "460")
    with pytest.raises(UsageError, match="identifier"):
        bundle("sgbake.glsl", "450", defines={"1BAD": 1})


def test_include_in_comment_is_defused(tmp_path):
    # moderngl (and some engine loaders) expand '#include' even inside comments.
    root = _tree(tmp_path, {"a.glsl": '// use: #include "a.glsl"\nfloat a;\n'})
    text = resolve("a.glsl", root=root).text
    assert "#include" not in text and "// use: # include" in text


def test_default_entry_bundles_every_family_once():
    src = bundle_source(bundle_mod.DEFAULT_ENTRY, "450")
    assert src.files[0] == "sgbake.glsl"
    assert "sgbake/sg.glsl" in src.files and "sgbake/sphere.glsl" in src.files
    assert src.text.count("struct SG {") == 1
    assert "#include" not in src.text
    # every line has an origin
    assert len(src.origins) == len(src.text.splitlines())


def test_user_file_includes_runtime_and_its_own_sibling(tmp_path):
    # A user's shader outside the runtime: runtime includes by root path, its own helpers beside it.
    _tree(tmp_path, {"shader/main.glsl": '#include "sgbake/sg.glsl"\n#include "helper.glsl"\nfloat m;\n',
                     "shader/helper.glsl": "float helper;\n"})
    out = resolve(tmp_path / "shader" / "main.glsl")
    assert "struct SG {" in out.text and "float helper;" in out.text
    assert out.files[1] == "sgbake/sg.glsl"


def test_malformed_include_is_an_error_not_dropped(tmp_path):
    root = _tree(tmp_path, {"a.glsl": '#include sgbake/sg.glsl\n'})
    with pytest.raises(InputError, match="line 1: malformed include"):
        resolve("a.glsl", root=root)


@pytest.mark.parametrize("target, words", [("/etc/passwd", "absolute include path"),
                                           ("../secret.glsl", "leaves"),
                                           ("sub/../../secret.glsl", "leaves")])
def test_includes_stay_under_the_root_and_beside_the_includer(tmp_path, target, words):
    """A bundle never copies a file from outside the runtime root and the including file's folder
    (``#include "/etc/passwd"`` and ``../`` escapes were inlined into the output)."""
    _tree(tmp_path, {"secret.glsl": "float SECRET;\n", "shader/main.glsl": f'#include "{target}"\nfloat m;\n',
                     "shader/sub/x.glsl": "float x;\n"})
    with pytest.raises(InputError, match=words) as err:
        resolve(tmp_path / "shader" / "main.glsl")
    assert "line 1" in str(err.value) and "\n" not in str(err.value)


def test_a_link_out_of_the_folder_is_refused(tmp_path):
    _tree(tmp_path, {"secret.glsl": "float SECRET;\n", "shader/main.glsl": '#include "link.glsl"\n'})
    (tmp_path / "shader" / "link.glsl").symlink_to(tmp_path / "secret.glsl")
    with pytest.raises(InputError, match="leaves"):
        resolve(tmp_path / "shader" / "main.glsl")


@pytest.mark.parametrize("value", ["1\n#error injected", "1\r#error injected", "1 \\", "a\0b"])
def test_define_values_cannot_add_lines(value):
    with pytest.raises(UsageError, match="one line"):
        bundle(defines={"X": value})
    assert "#define X 2" in bundle(defines={"X": "2"})
