"""`northbench station`: the operator's web page that runs the line.

The server never measures: each run is a `northbench run` process of its own, followed through
its run folder (`runs.py` is the only reader of the folders), so a closed browser or a killed
server never stops a run.
"""
