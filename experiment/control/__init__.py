"""The control chain of one tick: plant model, GPC (the MPC) and its QP backends, human-force estimator,
admittance and position loop, wired by ControlChain; plus the Sec. IV simulations (phri simulate)."""

from experiment.exports import lazy

__all__, __getattr__ = lazy(
    __name__,
    """
    chain: ChainConfig ChainOut ControlChain
    gpc: GPCParams AxisGPC
    plant: AxisParams AxisPlant Plant2D
    simulate: simulate load_scenario
""",
)
