"""Starting a graph: the graph's processes and their placement (one host or network
namespaces), ``mwcv up``, ``mwcv replay``, the mission report."""
