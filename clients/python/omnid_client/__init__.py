"""Python client for omnid, the composable diffusion-policy server.

    from omnid_client import PolicyClient
    c = PolicyClient("127.0.0.1:50051")
    r = c.predict("gab", observations, weights={"ga": 0.3, "gb": 0.7}, seed=1)
    r.actions  # (horizon, action_dim) numpy array in robot units

Errors raise grpc.RpcError carrying the server's status code and message.
"""
from .client import PolicyClient, PredictResult, Session, encode_png

__all__ = ["PolicyClient", "PredictResult", "Session", "encode_png"]
