"""Independent numeric implementations built from the same model file.

Used by the tests (``*_ref``) and the benchmarks as baselines:

* :func:`pinocchio_model`: a Pinocchio ``Model`` (``pip install pin``), one
  joint per model joint (the joint type's own: revolute, prismatic or helical about z)
  placed at the chain's fixed transform X_i,
  each link's inertia moved into its joint frame;
* :func:`rtb_robot`: a Corke Robotics Toolbox ``DHRobot`` from the DH table alone
  (standard or modified), the toolbox's own frames and ``rne``;
* :func:`numpy_rnea`: a plain numpy recursive Newton-Euler, written the way a user
  would write it from Craig's textbook, on DH frames and link-frame inertias;
* :func:`christoffel_symbols`: h_ijk as the Christoffel symbols of any mass matrix
  (Pinocchio's), by central differences.

Neither uses SymPy's derivation: only the model's numbers and the DH definitions.
"""
from __future__ import annotations


import numpy as np

from sdt_sym.model.kinematics import dh_link_transforms, link_transforms, rz as _rz, transform as _T
from sdt_sym.model.robot import RobotModel

__all__ = ["christoffel_symbols", "dh_link_transforms", "link_transforms", "numpy_rnea", "pinocchio_mass_matrix",
           "pinocchio_model", "rtb_robot"]


def pinocchio_model(model: RobotModel):
    """Build a ``pinocchio.Model`` of the same chain, each joint the Pinocchio model its
    type names (:meth:`sdt_sym.model.joints.JointType.pinocchio`: ``JointModelRZ``,
    ``JointModelPZ``, ``JointModelHZ(pitch)``)."""
    import pinocchio as pin

    pm = pin.Model()
    pm.name = model.name
    pm.gravity = pin.Motion(np.array(model.gravity, dtype=float), np.zeros(3))
    parent = 0
    prev_post = np.eye(4)
    for j, (pre, post) in zip(model.joints, link_transforms(model)):
        X = prev_post @ pre
        jid = pm.addJoint(parent, j.type.pinocchio(pin), pin.SE3(X[:3, :3], X[:3, 3]), j.name)
        R, p = post[:3, :3], post[:3, 3]
        com = R @ np.array(j.link.com) + p
        I_c = R @ np.array(j.link.inertia) @ R.T
        pm.appendBodyToJoint(jid, pin.Inertia(j.link.mass, com, I_c), pin.SE3.Identity())
        parent, prev_post = jid, post
    return pm


def pinocchio_parameter_map(model: RobotModel) -> np.ndarray:
    """``A`` (10n x 10n, block diagonal): Pinocchio's dynamic parameters of each joint's body from
    our link-frame ``pi_L``, by ``SE3.act`` on ``pin.Inertia`` of the placement of the link frame
    in the joint frame that :func:`pinocchio_model` uses.  The map is linear, so its
    columns are ``f(pi0 + e_k) - f(pi0)`` about the model's own parameters with 1 kg added
    (``pi0``: a link of no mass has no centre of mass for ``pin.Inertia``)."""
    import pinocchio as pin

    from sdt_sym.codegen.regressor import standard_parameters

    n = model.n
    pi0 = np.array(standard_parameters(model))[:10 * n]
    A = np.zeros((10 * n, 10 * n))
    for i, (_, post) in enumerate(link_transforms(model)):
        M = pin.SE3(post[:3, :3], post[:3, 3])
        base = pi0[10 * i:10 * i + 10].copy()
        base[0] += 1.0
        f0 = M.act(pin.Inertia.FromDynamicParameters(base)).toDynamicParameters()
        for k in range(10):
            e = base.copy()
            e[k] += 1.0
            A[10 * i:10 * i + 10, 10 * i + k] = M.act(pin.Inertia.FromDynamicParameters(e)).toDynamicParameters() - f0
    return A


def rtb_robot(model: RobotModel, tool=None):
    """A Corke Robotics Toolbox ``DHRobot`` of a DH model (standard or modified), no motors.

    Built from the DH table alone through the toolbox's own link classes
    (``RevoluteDH``/``PrismaticDH``, ``RevoluteMDH``/``PrismaticMDH``), so its
    kinematics and ``rne`` are independent of the project's frames.  A revolute
    joint's ``offset`` is the toolbox's ``offset``; a prismatic joint's fixed angle
    is its ``theta`` and its fixed ``d`` the toolbox's ``offset`` (``d = q + offset``).
    ``tool``: an optional position in the last link's frame, the toolbox's tool frame.

    Toolbox 1.5's compiled ``rne`` (and ``inertia``, ``gravload`` built on it) is wrong
    for a modified-DH chain whose first joint is prismatic (D_11 = 0 instead of the
    chain's mass); its ``rne_python`` is right there.
    """
    import roboticstoolbox as rtb

    if model.convention not in ("standard", "modified"):
        raise ValueError(f"rtb_robot builds DH models only, not {model.convention!r}")
    mdh = model.convention == "modified"
    links = []
    for j in model.joints:
        I = np.array(j.link.inertia)
        common = dict(a=j.a, alpha=j.alpha.value, m=j.link.mass, r=list(j.link.com),
                      I=[I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[1, 2], I[0, 2]], Jm=0.0, G=1.0, B=0.0,
                      Tc=[0.0, 0.0])
        links.append(j.type.rtb_link(rtb, mdh, j, common))      # NotImplementedError: no such DH link
    robot = rtb.DHRobot(links, name=model.name, gravity=list(model.gravity))
    if tool is not None:
        from spatialmath import SE3

        robot.tool = SE3.Trans(*[float(x) for x in tool])
    return robot


def numpy_rnea(model: RobotModel, q, qd, qdd, gravity: bool = True) -> np.ndarray:
    """Joint torques by a textbook recursive Newton-Euler in numpy, world frame.

    Each joint i turns about and/or slides along the unit axis ``a_i``
    through the point ``o_i``; every quantity is in base coordinates (Featherstone
    2008, ch. 5, in vector form), for a revolute joint:

    .. math::

        \\omega_i = \\omega_{i-1} + \\dot q_i a_i, \\quad
        \\dot\\omega_i = \\dot\\omega_{i-1} + \\ddot q_i a_i + \\omega_{i-1}\\times\\dot q_i a_i,

        \\ddot o_i = \\ddot o_{i-1} + \\dot\\omega_{i-1}\\times(o_i - o_{i-1})
                   + \\omega_{i-1}\\times(\\omega_{i-1}\\times(o_i - o_{i-1})),

    with ``\\ddot o_0 = -g``; a joint that slides (lead ``l_i``: 1 prismatic, the pitch
    helical) adds ``2\\omega\\times l_i\\dot q_i a_i + l_i\\ddot q_i a_i`` to ``\\ddot o_i``, and
    one that does not rotate leaves the rates alone.  Then Newton and Euler per link and
    the moments about ``o_i`` summed from the tip,
    ``\\tau_i = a_i \\cdot n_i + l_i\\, a_i \\cdot f_i`` (the first term if it rotates).
    The joint's rotation and lead come from ``joint.type`` (``rotates``, ``lead``);
    the recursion is written here, not taken from it.
    """
    q, qd, qdd = (np.asarray(x, dtype=float) for x in (q, qd, qdd))
    n = model.n
    T = np.eye(4)
    axes, points, coms, inertias = [], [], [], []
    types = [j.type for j in model.joints]
    turns = [t.rotates for t in types]
    lead = [t.lead for t in types]
    for i, (pre, post) in enumerate(link_transforms(model)):
        T = T @ pre                                   # joint frame, before the motion
        axes.append(T[:3, 2].copy())
        motion = _T(_rz(q[i]) if turns[i] else np.eye(3), [0, 0, lead[i] * q[i]])
        T = T @ motion
        points.append(T[:3, 3].copy())                # on the axis, after the motion
        T = T @ post                                  # link frame i
        link = model.joints[i].link
        coms.append(T[:3, :3] @ np.array(link.com) + T[:3, 3])
        inertias.append(T[:3, :3] @ np.array(link.inertia) @ T[:3, :3].T)
    g0 = np.array(model.gravity, dtype=float) if gravity else np.zeros(3)
    w = np.zeros(3)
    wd = np.zeros(3)
    acc = -g0                                         # acceleration of the previous axis point
    prev = np.zeros(3)
    F, N = [], []
    for i in range(n):
        r = points[i] - prev
        acc = acc + np.cross(wd, r) + np.cross(w, np.cross(w, r))
        acc = acc + lead[i] * (2 * np.cross(w, qd[i] * axes[i]) + qdd[i] * axes[i])
        if turns[i]:
            wd = wd + qdd[i] * axes[i] + np.cross(w, qd[i] * axes[i])
            w = w + qd[i] * axes[i]
        rc = coms[i] - points[i]
        ac = acc + np.cross(wd, rc) + np.cross(w, np.cross(w, rc))
        m = model.joints[i].link.mass
        F.append(m * ac)
        N.append(inertias[i] @ wd + np.cross(w, inertias[i] @ w) + np.cross(rc, m * ac))
        prev = points[i]
    tau = np.zeros(n)
    f = np.zeros(3)
    nm = np.zeros(3)
    for i in reversed(range(n)):
        if i + 1 < n:
            nm = nm + np.cross(points[i + 1] - points[i], f)
        f = F[i] + f
        nm = N[i] + nm
        tau[i] = axes[i] @ (lead[i] * f + (nm if turns[i] else 0.0))
    return tau


def pinocchio_mass_matrix(pm, data, q) -> np.ndarray:
    """Pinocchio's joint-space inertia matrix (``crba`` fills the upper triangle), whole."""
    import pinocchio as pin

    M = pin.crba(pm, data, np.asarray(q, dtype=float))
    return np.triu(M) + np.triu(M, 1).T


def christoffel_symbols(mass_matrix, q, eps: float = 1e-5) -> np.ndarray:
    """``c[i, j, k]``: the Christoffel symbols of the first kind of a mass matrix,

    .. math:: c_{ijk} = \\tfrac12 (\\partial_i d_{kj} + \\partial_j d_{ki} - \\partial_k d_{ij})

    (Spong, Hutchinson and Vidyasagar 2006, eq. 7.59), the derivatives by central
    differences of ``mass_matrix(q)`` (an n x n callable, e.g. Pinocchio's ``crba``)
    with step ``eps``: truncation error O(eps^2), rounding O(1e-16 / eps).
    """
    q = np.asarray(q, dtype=float)
    n = q.size
    dD = np.empty((n, n, n))                  # dD[i] = dD/dq_i
    for i in range(n):
        e = np.zeros(n)
        e[i] = eps
        dD[i] = (np.asarray(mass_matrix(q + e)) - np.asarray(mass_matrix(q - e))) / (2 * eps)
    # c[i, j, k] = (dD[i][k, j] + dD[j][k, i] - dD[k][i, j]) / 2
    return 0.5 * (np.einsum("ikj->ijk", dD) + np.einsum("jki->ijk", dD) - np.einsum("kij->ijk", dD))
