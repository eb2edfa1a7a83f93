"""The offline sentence encoder and its cache."""

import numpy as np

from physmodpo_core.text import TEXT_DIM, TextEncoder


def test_encodes_offline_unit_vectors_and_caches(tmp_path):
    enc = TextEncoder(cache_file=tmp_path / "cache.npz")
    texts = ["a person walks forward", "a person waves with the right hand", "a person walks forward"]
    e = enc.encode(texts)
    assert e.shape == (3, TEXT_DIM) and e.dtype == np.float32
    assert np.allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5)
    assert np.array_equal(e[0], e[2])
    # paraphrases are closer than unrelated captions
    p = enc.encode(["a person walks ahead"])[0]
    assert p @ e[0] > p @ e[1] + 0.3
    assert len(enc) == 3
    # a new encoder reads the cache file and needs no model for known texts
    again = TextEncoder(cache_file=tmp_path / "cache.npz")
    assert again._model is None and np.array_equal(again.encode(texts), e) and again._model is None
    assert enc.encode([]).shape == (0, TEXT_DIM)


def test_corrupt_cache_is_ignored(tmp_path):
    bad = tmp_path / "cache.npz"
    bad.write_bytes(b"not an npz")
    enc = TextEncoder(cache_file=bad)
    assert enc.encode(["a person jumps"]).shape == (1, TEXT_DIM)
    assert TextEncoder(cache_file=bad).encode(["a person jumps"]).shape == (1, TEXT_DIM)
