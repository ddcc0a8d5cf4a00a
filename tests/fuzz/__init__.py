"""Helpers of the seeded fuzz suite over the four untrusted inputs (no tests here).

* :mod:`fuzz.corpus` -- the valid inputs the mutations start from, made at run time: the
  shipped system and scenarios, a JSON rendering, SSP archives exported from the paper
  system, a table CSV and a system that reads it;
* :mod:`fuzz.textformats` -- TOML and JSON writers that can also write what a dict cannot
  hold (duplicate keys, deep nesting) and what the other format cannot (NaN in JSON);
* :mod:`fuzz.mutators` -- seeded mutators per format (TOML/JSON structure-aware and
  byte-level, SSP archives, CSV tables); ``make_case(corpus, fmt, seed, root)`` is one
  damaged input with the description of each mutation, reproducible from (fmt, seed);
* :mod:`fuzz.runner` -- a case in its own folder (own HOME, TMPDIR, SSP cache, FMU folder),
  checked in-process (``cosim.prepare``) or through the ``cosim`` command, with a snapshot
  of the watched root before and after, and the outcome with its violations;
* :mod:`fuzz.api_cases` -- hypothesis strategies over the keyword arguments of the Python
  API and the check that a call succeeds or raises a ``cosim.CosimError``.

Used by tests/test_fuzz_inputs.py (CI, about a minute) and benchmarks/fuzz_campaign.py
(the longer campaign and its report, docs/fuzzing.md).
"""
