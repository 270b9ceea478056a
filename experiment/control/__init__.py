"""The control chain of one tick: plant model, GPC (the MPC) and its QP backends, human-force estimator,
admittance and position loop, wired by ControlChain; plus the Sec. IV simulations (phri simulate)."""

from experiment.exports import lazy

_EXPORTS = {
    "ChainConfig": "experiment.control.chain",
    "ChainOut": "experiment.control.chain",
    "ControlChain": "experiment.control.chain",
    "GPCParams": "experiment.control.gpc",
    "AxisGPC": "experiment.control.gpc",
    "AxisParams": "experiment.control.plant",
    "AxisPlant": "experiment.control.plant",
    "Plant2D": "experiment.control.plant",
    "simulate": "experiment.control.simulate",
    "load_scenario": "experiment.control.simulate",
}
__all__ = list(_EXPORTS)
__getattr__ = lazy(__name__, _EXPORTS)
