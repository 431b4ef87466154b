"""A stage's error must reach the user as itself, also from a worker process: an exception that
does not pickle (nlopt's SWIG errors) is renamed to a RuntimeError that does, with its type and
message; one that pickles travels unchanged."""

from __future__ import annotations

import pickle
import threading

import pytest

from sgbake.errors import InputError
from sgbake.scene.tasks import LocalExecutor, portable


class _Unpicklable(Exception):
    def __init__(self, message):
        super().__init__(message)
        self.handle = threading.Lock()  # like a SwigPyObject: pickle refuses it

    def __reduce__(self):
        raise TypeError("cannot pickle 'SwigPyObject' object")


def _raises_unpicklable():
    raise _Unpicklable("line search failed")


def _raises_input_error():
    raise InputError("map has NaN", "/tmp/sky.exr")


def test_an_unpicklable_error_is_renamed_with_its_type_and_message():
    with pytest.raises(RuntimeError) as err:
        portable(_raises_unpicklable)
    assert "_Unpicklable" in str(err.value) and "line search failed" in str(err.value)
    assert err.value.__context__ is None and err.value.__cause__ is None
    pickle.loads(pickle.dumps(err.value))  # it travels

    pickling_support = pytest.importorskip("tblib.pickling_support")  # as Dask installs it: with the chain

    pickling_support.install(err.value)
    pickle.loads(pickle.dumps(err.value))


def test_a_picklable_error_travels_unchanged():
    with pytest.raises(InputError) as err:
        portable(_raises_input_error)
    assert str(err.value) == "/tmp/sky.exr: map has NaN"


def test_the_process_pool_delivers_the_renamed_error():
    """Through a real spawned pool: the message names the error, not the pickling failure."""
    executor = LocalExecutor(jobs=2)
    try:
        future = executor.submit(_raises_unpicklable)
        with pytest.raises(RuntimeError, match="line search failed"):
            future.result(timeout=120)
    finally:
        executor.close()
