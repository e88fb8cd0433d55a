"""The reconstruction-error reward: the PSNR grid of a GS model over Sun contexts × view directions
(``psnr``, eqs. 9–10), the Sun-conditioned SH maps fitted to it (``model``: the paper's MLP, eqs.
5–6; ``baselines``: static SH, interpolated per-context SH), their scoring (``evaluate``) and typed
configs (``config``). The package's ``__init__`` imports nothing, so a stage's content key covers
only the modules it really imports.
"""
