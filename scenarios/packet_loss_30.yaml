# 30 % of link datagrams lost throughout: retries carry the conversation.
version: 1
name: packet_loss_30
description: 30 % packet loss on the drone-to-drone link for the whole run.
seed: 24
link: {packet_loss: 0.3}
expect: {outcome: delivered}
