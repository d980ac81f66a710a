"""Everything Drake: the case studies' simulations and what they share (docs/design.md,
"Architecture").

Shared: ``case_study.py`` (a case study's declaration, the machine check, a primitive's trial),
``environment.py`` (the registry of case studies and the ``--env drake`` plugin: start here),
``specs.py`` (a primitive's declaration), ``scenario_files.py`` (scenario files), ``cli.py``
(``im-drake replay``). Each case study is a folder with its own ``__init__`` saying where its
pieces live: ``grab_strut/`` (the PUMA 560 grasping a strut) and ``reactor/`` (the CSTR).
"""
