"""Figures of the numerical study (placeholder: filled in by the analysis work)."""


def study_figures(records, delta, scenario, out):
    return []
