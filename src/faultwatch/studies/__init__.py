"""Reproducible studies: runs that produce tables and reports, not library API.

Each module here reproduces one study (the thesis re-run, the scenario suite, the
Tennessee Eastman and SKAB benchmarks). Studies may import anything in the library;
the library never imports a study.

May import: nothing (the studies are its submodules, imported by name).
"""
