"""softregen: growing, evolving and regenerating soft voxel robots with neural cellular automata.

A reproduction of Horibe, Walker, Berg Palm, Sudhakaran and Risi, "Severe Damage Recovery in
Evolving Soft Robots through Differentiable Programming" (Genetic Programming and Evolvable
Machines, 2022). Modules are named after the paper's concepts; see README.md for the map.
"""

__version__ = "0.1.0"
