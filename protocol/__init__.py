"""What crosses a wire and what everyone agrees on.

Message schemas, key expressions, deployment configuration, carpet and floor
geometry, pose estimators and codecs. Pure: no I/O, no threads — it decodes
text and bytes it is given and never opens a file or a socket itself
(``tests/protocol/test_purity.py`` checks every module).
"""
