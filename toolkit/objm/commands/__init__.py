"""The tasks behind the command line: benchmark (objm run), classify, and the crop sources they read."""
