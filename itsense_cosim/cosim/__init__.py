"""Co-simulation: blocks with declared ports, their composition, FMU units and the master."""

from .block import Block, Port
from .compose import compose
from .fmu_unit import FMUUnit
from .graph import Connection, check_graph, graph_problems
from .master import BlockUnit, Master, check_connections

__all__ = ["Block", "Port", "Connection", "check_graph", "graph_problems", "compose", "FMUUnit",
           "BlockUnit", "Master", "check_connections"]
