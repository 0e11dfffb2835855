"""What the followers share: the holds (`holds.py`: what a broadcast stands for between
broadcasts), the broadcast medium on the configured graph (`fixed.py`) and on a graph that
changes (`switching.py`), both behind one interface (`medium.py`), the imperfect channel
(`channel.py`) and the radio's link model (`radio.py`)."""
