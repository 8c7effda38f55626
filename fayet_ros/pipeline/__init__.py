"""The application layer: streams to windows to estimates (the one implementation behind the
command line, the node and the fleet), offline identification of a bag, settings, priors from
files, where the node saves."""
