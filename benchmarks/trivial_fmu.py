"""A pythonfmu slave that does nothing: the FMI plumbing floor for the benchmarks.

It declares ``MAX_PORTS`` Real inputs ``u0..`` and outputs ``y0..`` (plain pythonfmu variables,
no guards) and a ``do_step`` that returns at once, so timing setReal + doStep + getReal on it
measures what pythonfmu and fmpy cost per call, independent of any model.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real

MAX_PORTS = 16


class TrivialFmu(Fmi2Slave):
    """No physics: inputs are stored, outputs stay at 0, doStep returns immediately."""

    author = "wacrobot project"
    description = "Benchmark floor: a pythonfmu co-simulation slave whose doStep does nothing"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for i in range(MAX_PORTS):
            setattr(self, f"u{i}", 0.0)
            setattr(self, f"y{i}", 0.0)
            self.register_variable(Real(f"u{i}", causality=Fmi2Causality.input))
            self.register_variable(Real(f"y{i}", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        return True
