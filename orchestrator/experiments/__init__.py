"""Experiments: the paper's resumable sweep and the report (tables and figures) built from it."""
