"""The evaluation study (the paper's Section V with a true-error view beside it).

``perception.evaluate`` is the command; this package holds its parts: configuration, labels, the
detector runner, the consistency measures, figures and the report.
"""
