"""The protocol layer: the four experimental tests (CD, FDFT, B2FOL, BDFT).

Declarative test definitions, band-limited random excitation, closed-loop random control of
stinger force or seat acceleration, the runner that executes one test as a plan over the
drivers, and the campaign that chains the tests of one subject.
"""
