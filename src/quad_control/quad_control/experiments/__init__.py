"""Experiment drivers and CLIs over the core (one module per driver).

The core (``quad_control.core``) never imports this package; these modules may import any
core module (test/core/test_import_structure.py).

- :mod:`.observer_compare`: the disturbance-observer table of docs/observer.md.
- :mod:`.shaping_table`: the thrust-aware climb's model keys, bounds and closed-loop table
  (docs/reference_shaping.md).
- :mod:`.scenario_cli`: params files, cases, profiles and variants of a run, for the scripts.
"""
