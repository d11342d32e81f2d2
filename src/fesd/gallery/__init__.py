"""The gallery: the lecture's experiments and the optimal control examples, built on
the library's public entry points (`fesd.simulate`, `fesd.Ocp`, `fesd.reference`).

`ocp_examples` holds the problems of the lecture's optimal control section and
the flagship comparison (``fesd ocp``); `lecture` the lecture's figures and
tables (``fesd lecture``). Nothing in the library imports the gallery.
"""
