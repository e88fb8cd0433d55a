"""Statistics over seeds of the experiment: per-model interquartile means and bootstrap intervals,
paired differences between models with Wilcoxon signed-rank tests, win rates and probabilities of
improvement (:mod:`splatrl.stats.seeds`), and the ``sweep`` config section (:mod:`splatrl.stats.config`).

Imports nothing on import (the stage keys of the modules that use it follow imports statically).
"""
