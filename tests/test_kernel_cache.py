"""The contact kernels' Numba cache follows their sources across modules."""

from __future__ import annotations

from contour_fenicsx.contact import _cache


def _layout(tmp_path):
    for name in ("_a", "_b"):
        (tmp_path / f"{name}.py").write_text(f"# kernel {name}\n")
    cache = tmp_path / "__pycache__"
    return cache


def _fill(cache):
    files = [cache / "_a.f-1.py312.nbi", cache / "_a.f-1.py312.1.nbc", cache / "_b.g-2.py312.nbi", cache / "_a.cpython-312.pyc"]
    for f in files:
        f.write_bytes(b"x")
    return files


def test_a_change_in_one_module_drops_every_cached_kernel(tmp_path):
    cache = _layout(tmp_path)
    mods = ("_a", "_b")
    assert not _cache.refresh(tmp_path, mods)  # first import: only the digest is written
    assert (cache / _cache._STAMP).read_text().strip() == _cache.sources_digest(tmp_path, mods)
    files = _fill(cache)
    assert not _cache.refresh(tmp_path, mods)  # unchanged sources: the cache stays
    assert all(f.exists() for f in files)
    (tmp_path / "_b.py").write_text("# kernel _b, edited\n")  # _a's kernels may inline _b's
    assert _cache.refresh(tmp_path, mods)
    assert not any(f.exists() for f in files[:3])
    assert files[3].exists()  # Python's own bytecode is left alone
    assert (cache / _cache._STAMP).read_text().strip() == _cache.sources_digest(tmp_path, mods)
    assert not _cache.refresh(tmp_path, mods)


def test_the_package_lists_every_module_with_cached_kernels():
    here = _cache._HERE
    cached = {p.stem for p in here.glob("_*.py") if "cache=True" in p.read_text()} - {"_kernels", "_cache"}
    assert cached == set(_cache.KERNEL_MODULES)
