"""What VGG16 sees: the network and its weights, fc6, the PCA and the views it is shown."""
