"""The paper's mathematics: graph, observer, triggers, network, consensus law, conditions,
and the paper's linear plant. numpy and scipy only; nothing here knows about MuJoCo."""
