"""B2 Variable Information Gains (the thesis's contribution, ``docs/controllers.md`` section 2).

DisCoverage over ``Phi = Phi_static + Phi_dynamic``. The world maintains Phi_dynamic (Gaussians at
found mines in locally dense spots, or the thesis-literal ``unit`` variant: scenario field
``vig_mode``), so the controller only reads ``world.gain`` instead of ``world.gain_static``.
"""

from baselines.discoverage import DisCoverage


class VIG(DisCoverage):
    """DisCoverage with ``gain="total"`` by default; every DisCoverage parameter applies."""

    name = "vig"
    default_gain = "total"
