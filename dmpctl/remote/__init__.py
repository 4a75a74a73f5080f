"""The robot over the network, as the paper's SL_robcom: the wire protocol, the 1 kHz server
(``dmpctl serve``, needs MuJoCo) and the client (numpy only). Above the simulator, below tasks:
the server knows no task file; a task is planned on the client's side.

    from dmpctl.remote.client import Client     # the client alone imports no simulator
    from dmpctl.remote.server import Server, ServerConfig
"""
