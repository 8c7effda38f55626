"""The command-line front ends (argparse): fayet_identify, fayet_simulate, fayet_fleet (Dask),
fayet_excite."""
