"""Mitsuba variant selection: a variant that runs here, and never one over the user's choice.

:func:`ensure_variant` runs when Mitsuba and ``mi_tspenv`` are both imported (see
:func:`mi_tspenv.render.plugins.activate`): it keeps the variant the user set, and sets one
only when none is (``llvm_ad_rgb`` when Dr.Jit holds a libLLVM >= 16, else ``scalar_rgb`` with
one warning line). An LLVM variant is replaced only when it would abort the process (Dr.Jit
holds an older libLLVM, see :mod:`mi_tspenv.llvm`): then ``scalar_rgb``, with a warning.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable

import mitsuba as mi

from ..llvm import (
    MIN_LLVM_MAJOR,
    llvm_usable,
    loaded_llvm_major,
    no_llvm_message,
    prepare_llvm_env,
)

#: The variant used when a usable LLVM is present.
LLVM_VARIANT = "llvm_ad_rgb"
#: The variant used otherwise.
SCALAR_VARIANT = "scalar_rgb"


def choose_variant(
    available: Iterable[str], libllvm: str | None, loaded_major: int | None = None,
    drjit_imported: bool = False,
) -> str:
    """The variant to use, given the variants Mitsuba offers and the libLLVM found.

    Parameters
    ----------
    available
        ``mitsuba.variants()``.
    libllvm
        Result of :func:`mi_tspenv.llvm.find_libllvm` (or ``prepare_llvm_env``).
    loaded_major
        Result of :func:`mi_tspenv.llvm.loaded_llvm_major`: the libLLVM Dr.Jit really loaded.
    drjit_imported
        Whether ``drjit`` is imported; then ``loaded_major`` decides alone (None: no LLVM).

    Returns
    -------
    str
        ``llvm_ad_rgb`` when it is available and a usable libLLVM is (or will be) loaded, else
        ``scalar_rgb``.

    Raises
    ------
    RuntimeError
        When Mitsuba offers neither variant.
    """
    available = list(available)
    if drjit_imported or loaded_major is not None:
        usable = loaded_major is not None and loaded_major >= MIN_LLVM_MAJOR
    else:
        usable = libllvm is not None
    if usable and LLVM_VARIANT in available:
        return LLVM_VARIANT
    if SCALAR_VARIANT not in available:
        raise RuntimeError(f"mitsuba offers neither {LLVM_VARIANT} nor {SCALAR_VARIANT}")
    return SCALAR_VARIANT


def set_variant(name: str | None = None) -> str:
    """Select a Mitsuba variant (this package's plugins are registered in every variant).

    Parameters
    ----------
    name
        A Mitsuba variant name. None picks ``llvm_ad_rgb`` when a usable LLVM is loaded and
        ``scalar_rgb`` otherwise (with one warning line).

    Returns
    -------
    str
        The variant now active.

    Raises
    ------
    RuntimeError
        When ``name`` is an LLVM variant and Dr.Jit has no libLLVM >= ``MIN_LLVM_MAJOR``.
    """
    libllvm = prepare_llvm_env()
    if name is None:
        name = choose_variant(mi.variants(), libllvm, loaded_llvm_major(), drjit_imported=True)
        if name != LLVM_VARIANT:
            warnings.warn(f"mi_tspenv: {no_llvm_message()}; using {SCALAR_VARIANT}",
                          RuntimeWarning, stacklevel=2)
    elif name.startswith("llvm") and not llvm_usable():
        raise RuntimeError(f"variant {name!r} cannot run: {no_llvm_message()}")
    mi.set_variant(name)
    return name


def ensure_variant() -> str:
    """Keep the selected Mitsuba variant, or select one with :func:`set_variant` when none is.

    An LLVM variant selected while Dr.Jit holds a libLLVM that would abort the process is
    replaced by ``scalar_rgb`` (with a warning); any other choice of the user is kept.

    Returns
    -------
    str
        The active variant.
    """
    current = mi.variant()
    if current is None:
        return set_variant(None)
    if current.startswith("llvm") and not llvm_usable():
        warnings.warn(f"mi_tspenv: variant {current!r} would abort: {no_llvm_message()}; "
                      f"switching to {SCALAR_VARIANT}", RuntimeWarning, stacklevel=2)
        return set_variant(SCALAR_VARIANT)
    return current
