"""Sources of the project's FMUs: one script per model, and the shared ``servo`` package.

Each ``<Model>.py`` defines one pythonfmu slave class named ``<Model>``; ``servo/`` holds
the physics, control laws and metadata as plain functions that know nothing of FMI, plus
the thin FMI wrapper base class. ``cosim/build.py`` bundles ``servo/`` into each FMU.
"""
