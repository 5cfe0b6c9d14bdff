"""Contact force and wrench from an estimated external joint torque.

:func:`contact_force` (one sample) and :func:`contact_forces` (a stack of rows) solve
J(q)^T w = tau_ext (module :mod:`ndob.contact.solve`) and return a :class:`Contact`;
:func:`localize_contact` finds where a single contact is (:mod:`ndob.contact.localize`).
"""

from .localize import ContactLocation, localize_contact
from .solve import DEFAULT_COND_MAX, Contact, contact_force, contact_forces

__all__ = [
    "DEFAULT_COND_MAX",
    "Contact",
    "ContactLocation",
    "contact_force",
    "contact_forces",
    "localize_contact",
]
