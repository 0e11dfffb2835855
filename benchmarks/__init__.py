"""Benchmarks behind ``detc bench paper|transport|sweep|viewer|longrun``: each prints its figures.

Speed and memory targets are met here, not in timed tests (the machines are shared and
noisy): every benchmark compares as ratios within one run where it can.
"""
