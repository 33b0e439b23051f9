"""The drive as equations, each written once: friction, the plant and both control schemes,
and their digital implementation (sampling, quantisation, hold, delay) with the linear
models of the loop. Everything else asks these objects; nothing here simulates or solves.
"""
