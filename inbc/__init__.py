"""INBC: incremental nonparametric Bayesian clustering and the traversability learner built on it."""
from inbc.classifier import BhattacharyyaKNN, ClusterLabels, bhattacharyya_distance, cluster_labels
from inbc.clusterer import INBC, NotFittedError
from inbc.normal_wishart import NIWPrior
from inbc.pu_classifier import PULogistic, hellinger_embedding
from inbc.traversability import p_traversable

__all__ = ["INBC", "NIWPrior", "NotFittedError", "BhattacharyyaKNN", "ClusterLabels", "bhattacharyya_distance",
           "cluster_labels", "PULogistic", "hellinger_embedding", "p_traversable"]
