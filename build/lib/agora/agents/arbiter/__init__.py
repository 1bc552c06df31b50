"""The Coalition Arbiter (3.2.1, 5.2.2): proposals, sealed bids, auctions and coalitions."""
