"""Who hears whom: the followers' graph and the leader's pins (`graph.py`), the graph in force at
an instant as a radio decided it (`topology.py`), and a switching sequence of graphs for the
linear plant's continuous simulator (`schedule.py`)."""
