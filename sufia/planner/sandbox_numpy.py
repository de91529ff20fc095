"""The numpy the LLM's code gets: an allow-list of names, not the module minus a deny-list.

A numpy upgrade adds names; none of them reaches the code until it is listed here. Left out on
purpose: the test runners (``np.test`` runs pytest with arguments the caller chooses), raw-memory
constructors (``ndarray(buffer=, offset=)``, ``frombuffer``, ``recarray``, ``memmap``), files,
object and void dtypes (``object_``, ``dtype``, ``frompyfunc``), and module state that would
outlive a block (``set_printoptions``, ``seterr``, ``errstate``, ``sctypeDict``, ``typecodes``).

Functions are wrapped so that a dtype argument naming an object or void type (``'O'``, ``list``,
``[('a', 'O')]``) and a ``buffer=`` argument are refused; ufuncs and types are handed out as they
are (their methods and ``isinstance`` keep working). ``np.ndarray`` answers ``isinstance`` but
cannot be called.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy

NUMPY_NAMES = frozenset(["False_", "True_", "abs", "absolute", "acos", "acosh", "add", "all", "allclose", "amax", "amin", "angle", "any", "append", "apply_along_axis", "apply_over_axes", "arange", "arccos", "arccosh", "arcsin", "arcsinh", "arctan", "arctan2", "arctanh", "argmax", "argmin", "argpartition", "argsort", "argwhere", "around", "array", "array2string", "array_equal", "array_equiv", "array_repr", "array_split", "array_str", "asanyarray", "asarray", "asarray_chkfinite", "ascontiguousarray", "astype", "atan", "atan2", "atanh", "atleast_1d", "atleast_2d", "atleast_3d", "average", "bincount", "bitwise_and", "bitwise_count", "bitwise_invert", "bitwise_not", "bitwise_or", "bitwise_xor", "block", "bool", "bool_", "broadcast_arrays", "broadcast_shapes", "broadcast_to", "c_", "cbrt", "ceil", "clip", "column_stack", "complex128", "complex64", "concat", "concatenate", "conj", "conjugate", "convolve", "copy", "copysign", "corrcoef", "correlate", "cos", "cosh", "count_nonzero", "cov", "cross", "cumprod", "cumsum", "cumulative_prod", "cumulative_sum", "deg2rad", "degrees", "delete", "diag", "diag_indices", "diagflat", "diagonal", "diff", "digitize", "divide", "divmod", "dot", "double", "dsplit", "dstack", "e", "ediff1d", "einsum", "empty", "empty_like", "equal", "euler_gamma", "exp", "exp2", "expand_dims", "expm1", "extract", "eye", "fabs", "fill_diagonal", "finfo", "fix", "flatnonzero", "flip", "fliplr", "flipud", "float16", "float32", "float64", "float_power", "floating", "floor", "floor_divide", "fmax", "fmin", "fmod", "format_float_positional", "format_float_scientific", "frexp", "full", "full_like", "gcd", "geomspace", "gradient", "greater", "greater_equal", "heaviside", "histogram", "histogram2d", "histogram_bin_edges", "hsplit", "hstack", "hypot", "identity", "iinfo", "imag", "indices", "inexact", "inf", "inner", "insert", "int16", "int32", "int64", "int8", "int_", "integer", "interp", "intersect1d", "intp", "invert", "isclose", "iscomplex", "isfinite", "isin", "isinf", "isnan", "isneginf", "isposinf", "isreal", "isscalar", "issubdtype", "kron", "lcm", "ldexp", "left_shift", "less", "less_equal", "lexsort", "linspace", "log", "log10", "log1p", "log2", "logaddexp", "logaddexp2", "logical_and", "logical_not", "logical_or", "logical_xor", "logspace", "matmul", "matrix_transpose", "max", "maximum", "mean", "median", "meshgrid", "mgrid", "min", "minimum", "mod", "modf", "moveaxis", "multiply", "nan", "nan_to_num", "nanargmax", "nanargmin", "nancumprod", "nancumsum", "nanmax", "nanmean", "nanmedian", "nanmin", "nanpercentile", "nanprod", "nanquantile", "nanstd", "nansum", "nanvar", "ndim", "ndenumerate", "ndindex", "negative", "newaxis", "nextafter", "nonzero", "not_equal", "number", "ogrid", "ones", "ones_like", "outer", "pad", "partition", "percentile", "permute_dims", "pi", "polyfit", "polyval", "positive", "pow", "power", "prod", "ptp", "quantile", "r_", "rad2deg", "radians", "ravel", "reciprocal", "remainder", "repeat", "reshape", "right_shift", "rint", "roll", "rot90", "round", "s_", "searchsorted", "select", "setdiff1d", "shape", "sign", "signbit", "sin", "sinc", "sinh", "size", "sort", "split", "sqrt", "square", "squeeze", "stack", "std", "subtract", "sum", "swapaxes", "take", "take_along_axis", "tan", "tanh", "tensordot", "tile", "trace", "transpose", "trapezoid", "tri", "tril", "triu", "true_divide", "trunc", "uint16", "uint32", "uint64", "uint8", "union1d", "unique", "unravel_index", "unstack", "unwrap", "vdot", "vecdot", "vsplit", "vstack", "where", "zeros", "zeros_like"])
LINALG_NAMES = frozenset(["LinAlgError", "cholesky", "cond", "cross", "det", "diagonal", "eig", "eigh", "eigvals", "eigvalsh", "inv", "lstsq", "matmul", "matrix_norm", "matrix_power", "matrix_rank", "matrix_transpose", "multi_dot", "norm", "outer", "pinv", "qr", "slogdet", "solve", "svd", "svdvals", "tensordot", "tensorinv", "tensorsolve", "trace", "vecdot", "vector_norm"])
FFT_NAMES = frozenset(["fft", "fft2", "fftfreq", "fftn", "fftshift", "hfft", "ifft", "ifft2", "ifftn", "ifftshift", "ihfft", "irfft", "irfft2", "irfftn", "rfft", "rfft2", "rfftfreq", "rfftn"])


class NumpyRefused(Exception):
    """A numpy call the sandbox does not run (object dtype, raw buffers)."""


class _NdarrayMeta(type):
    def __instancecheck__(cls, value: Any) -> bool:
        return isinstance(value, numpy.ndarray)

    def __subclasscheck__(cls, other: type) -> bool:
        return issubclass(other, numpy.ndarray)

    def __call__(cls, *args: Any, **kwargs: Any) -> Any:
        raise NumpyRefused("np.ndarray(...) cannot be called here; make arrays with np.array, np.zeros or np.full")

    def __repr__(cls) -> str:
        return "<class 'numpy.ndarray'>"


class ndarray(metaclass=_NdarrayMeta):  # noqa: N801 - it stands for numpy.ndarray
    """``isinstance(x, np.ndarray)`` works; constructing arrays over raw memory does not."""


def _refuses_dtype(value: Any) -> bool:
    if isinstance(value, str):
        if len(value) > 64:
            return False
    elif not isinstance(value, (type, numpy.dtype, list, dict)):
        return False
    try:
        dtype = numpy.dtype(value)
    except (TypeError, ValueError, SyntaxError, KeyError):
        return False
    return dtype.hasobject or dtype.kind == "V"


def guarded(function: Callable[..., Any]) -> Callable[..., Any]:
    """``function`` refusing object/void dtypes and raw buffers in its arguments."""

    def numpy_call(*args: Any, **kwargs: Any) -> Any:
        if "buffer" in kwargs:
            raise NumpyRefused(f"np.{function.__name__}(buffer=...) is not available here")
        for value in (*args, *kwargs.values()):
            if _refuses_dtype(value):
                raise NumpyRefused(f"object and void dtypes are not available here (np.{function.__name__})")
        return function(*args, **kwargs)

    numpy_call.__name__ = numpy_call.__qualname__ = getattr(function, "__name__", "numpy_function")
    numpy_call.__doc__ = getattr(function, "__doc__", None)
    return numpy_call


def allowed_attributes(module: Any, names: frozenset[str]) -> dict[str, Any]:
    """The listed names of ``module`` that exist in this numpy, functions guarded."""
    attributes: dict[str, Any] = {}
    for name in sorted(names):
        value = getattr(module, name, None)
        if value is None and name != "newaxis":
            continue
        if callable(value) and not isinstance(value, (type, numpy.ufunc)) and not hasattr(value, "__getitem__"):
            value = guarded(value)
        attributes[name] = value
    if module is numpy:
        attributes["ndarray"] = ndarray
    return attributes
