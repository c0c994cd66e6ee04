"""Building this project's FMUs: the Python FMUs with pythonfmu and pythonfmu3 (python_fmus),
the modelDescriptions (description), the native C twins (native, with the config.h of
cheader), the default FMUs of the command line and the API (fmus) and the FMI
cross-check artefacts (crosscheck). It may import fmu_src (the contract, the model) and
cosim.master; crosscheck, which records the controller's inputs in a closed-loop run, also
runs that run through cosim.studies.scenarios. Nothing here imports cosim.cli or cosim.api.
"""
