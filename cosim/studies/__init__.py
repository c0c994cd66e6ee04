"""What is done with the master: the paper's scenarios (scenarios; wiring: the contract's
connections and recorded variables), metrics, figures (plots), the monolithic references
(monolithic), --set values (overrides), SSP packages (ssp), the bench (bench) and the
Dask sweep (sweep). It may import cosim.master, fmu_src, and cosim.build where it needs
FMUs built (the bench's stand-ins); not cosim.cli or cosim.api, which sit on top of it.
"""
