"""The one batch / outputs key schema used by datasets, models, losses, the trainer and the evaluators.

Batch (what a dataset item holds; the DataLoader adds the leading batch dimension B)
-----------------------------------------------------------------------------------
``("color", f, s)``      (B, 3, H/2^s, W/2^s) float in [0, 1]: frame offset ``f`` (0 = target, -1, 1, ...)
                         at pyramid scale ``s``, **not colour-augmented** (flip and scale-crop are geometric
                         and do apply), except with ``data.jitter_style`` vid2depth or gordon, whose readers
                         augment the one stack that networks and losses share. Targets of the photometric
                         losses and sources that get warped.
``("color_aug", f, s)``  same shape: colour-jittered copy; the only thing fed to networks. In training
                         batches of the monodepth2 jitter style it exists at scale 0 only (the one scale
                         the networks read), made on the training device by ``Trainer.prepare_batch``.
``("K", s)``             (B, 4, 4) intrinsics of the image at scale ``s`` (pixel units, KITTI P_rect
                         scaled to the training size and divided by 2^s; principal point mirrored on flip).
``("inv_K", s)``         (B, 4, 4) its inverse.
``"depth_gt"``           list of B tensors (1, H_gt, W_gt): Velodyne-projected depth at each image's original
                         size, which differs between KITTI's dates (a list, not a stacked tensor:
                         ``data.build.collate_batch``), 0 = no return (only when the dataset is built with
                         ``load_depth=True``).
``"index"``              (B,) int64 line index in the split file.
Odometry datasets add ``("pose_gt", f)`` (B, 4, 4): camera pose of frame ``f`` in the coordinates of
camera 0 at frame 0 (KITTI ``poses/NN.txt``), when poses exist.

Outputs (what a model returns; losses read these)
-------------------------------------------------
``("disp", f, s)``       (B, 1, H/2^s, W/2^s) network disparity of frame ``f`` at scale ``s`` (the sigmoid
                         output for monodepth2, ``10 sigmoid + 0.01`` for DispNet). Frame 0 always; other
                         frames when a loss needs ``DEPTH_ALL_FRAMES``.
``("depth", f, s)``      same shape: depth converted from that disparity by the depth network's rule.
``("depth_full", f, s)`` (B, 1, H, W): depth from the disparity bilinearly upsampled to full resolution
                         (monodepth2's multi-scale rule), present when a loss needs ``FULL_RES_DEPTH``.
``("T", a, b)``          (B, 4, 4) rigid transform mapping 3-D points in camera ``a``'s frame to camera ``b``'s
                         frame (the paper's ``T_{a->b}``; ``b_T_a`` in kornia naming). The model always returns
                         ``("T", 0, f)`` for every source ``f``; with ``POSE_BOTH_DIRECTIONS`` also ``("T", f, 0)``.
``("exp_mask", f, s)``   (B, 1, H/2^s, W/2^s) explainability mask of source ``f`` (Zhou et al.), in (0, 1).
``("exp_logit", f, s)``  same shape: the logit whose sigmoid is that mask (present with ``("exp_mask", f, s)``).
``("K", s)``             (B, 4, 4) **learned** intrinsics at scale ``s`` (same layout and pixel units as the
                         batch key), present only when the pose network predicts them (``resnet_pose`` with
                         ``learn_intrinsics``, Gordon et al.): the mean over its passes of the intrinsics head's
                         ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` at the input size, divided by ``2^s``.
``("inv_K", s)``         (B, 4, 4) its inverse. Losses read intrinsics with ``losses.common.fetch_intrinsics``,
                         which prefers these outputs over the batch's calibration, so that a model with learned
                         intrinsics is trained and evaluated with its own camera everywhere.

Losses declare what they need in a class attribute ``needs`` (a set of the constants below); the trainer
passes the union of all losses' needs to the model, which computes exactly that once per step.
"""

from __future__ import annotations

#: Depth (and disparity) for every frame id, not only the target (WCL, ICP, depth consistency).
DEPTH_ALL_FRAMES = "depth_all_frames"
#: ``("depth_full", f, s)``: each scale's disparity upsampled to full resolution, then converted.
FULL_RES_DEPTH = "full_res_depth"
#: ``("T", f, 0)`` as well as ``("T", 0, f)``.
POSE_BOTH_DIRECTIONS = "pose_both_directions"
#: Explainability masks ``("exp_mask", f, s)`` from a pose network that has them.
EXPLAINABILITY_MASK = "explainability_mask"

ALL_NEEDS = frozenset({DEPTH_ALL_FRAMES, FULL_RES_DEPTH, POSE_BOTH_DIRECTIONS, EXPLAINABILITY_MASK})
