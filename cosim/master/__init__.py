"""The co-simulation master: FMI 2.0 and 3.0 slaves driven through fmpy (fmi2, fmi3,
slaves), Model Exchange FMUs integrated by the master (model_exchange), connections and
their evaluation order (connections), the call plan of a communication point (plan), the
stepping loop (loop), the recording of rows (recording) and Ctrl-C between steps
(interrupt). It knows FMI and the FMUs' modelDescriptions, not this project's FMUs: it
imports nothing from fmu_src, cosim.build, cosim.studies, cosim.cli or cosim.api, and what
it needs of the contract (the loop's connections, say) is passed in by its callers.
"""
