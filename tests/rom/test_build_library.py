"""build_library: the core's cache, hash and error reporting for any list of C sources."""

import ctypes

import pytest

from gbrom.errors import ParameterError
from gbrom.rom.native.binding import NativeBuildError, build_library, native_available

pytestmark = pytest.mark.skipif(not native_available(), reason="no C compiler here")


def test_sources_build_once_into_the_cache_and_rebuild_when_edited(tmp_path, monkeypatch):
    monkeypatch.setenv("GBROM_NATIVE_CACHE", str(tmp_path / "cache"))
    (tmp_path / "inc").mkdir()
    header = tmp_path / "inc" / "answer.h"
    header.write_text("#define ANSWER 42\n")
    src = tmp_path / "answer.c"
    src.write_text('#include "answer.h"\nint answer(void) { return ANSWER; }\n')
    path = build_library([src, header], "libanswer.so")
    assert path.is_relative_to(tmp_path / "cache")
    assert ctypes.CDLL(str(path)).answer() == 42
    stamp = path.stat().st_mtime_ns
    assert build_library([src, header], "libanswer.so") == path and path.stat().st_mtime_ns == stamp
    header.write_text("#define ANSWER 43\n")  # a header is part of the key
    other = build_library([src, header], "libanswer.so")
    assert other != path and ctypes.CDLL(str(other)).answer() == 43


def test_a_failing_build_says_why(tmp_path, monkeypatch):
    monkeypatch.setenv("GBROM_NATIVE_CACHE", str(tmp_path / "cache"))
    src = tmp_path / "broken.c"
    src.write_text("int broken(void) { return }\n")
    with pytest.raises(NativeBuildError, match="compiling the C library failed"):
        build_library([src], "libbroken.so")
    with pytest.raises(ParameterError, match=r"\.c file"):
        build_library([], "libnothing.so")
