//! Sub-tasks: an action and what it acts on.

use core::fmt;

/// What the body does in a sub-task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Action {
    /// Walk to a target (an object, a floor point or the user).
    Walk,
    /// Sit on an object (a seat).
    Sit,
    /// Lie on an object (a bed, a sofa).
    Lie,
    /// Stand up from sitting.
    StandUp,
    /// Get up from lying.
    GetUp,
}

impl Action {
    /// The action's words in the text form (`"walk to"`, `"sit on"`, `"stand up"`, ...).
    pub fn phrase(self) -> &'static str {
        match self {
            Action::Walk => "walk to",
            Action::Sit => "sit on",
            Action::Lie => "lie on",
            Action::StandUp => "stand up",
            Action::GetUp => "get up",
        }
    }
}

/// What a sub-task acts on.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// A named object of the scene (`sofa`, `bed_2`); resolved by goal placement.
    Object(String),
    /// A point on the floor, `(x, y)` metres in the scene frame (z is up).
    Point(f32, f32),
    /// The user (the headset's position projected on the floor).
    User,
}

impl Target {
    /// An object target.
    pub fn object(name: impl Into<String>) -> Self {
        Target::Object(name.into())
    }
}

/// One step of a task.
#[derive(Debug, Clone, PartialEq)]
pub struct SubTask {
    /// What to do.
    pub action: Action,
    /// What to do it to: `Some` for walk (any target) and sit/lie (an object), `None` for
    /// stand up and get up.
    pub target: Option<Target>,
}

/// A sub-task whose target does not fit its action.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SubTaskError {
    /// Walk, sit and lie need a target.
    #[error("'{}' needs a target", .0.phrase())]
    MissingTarget(Action),
    /// Sit and lie act on objects only.
    #[error("'{p}' needs an object, not {t}", p = .0.phrase(), t = .1)]
    NeedsObject(Action, String),
    /// Stand up and get up take no target.
    #[error("'{}' takes no target", .0.phrase())]
    UnexpectedTarget(Action),
    /// A point target has a non-finite coordinate.
    #[error("point target ({0}, {1}) is not finite")]
    NonFinitePoint(f32, f32),
}

impl SubTask {
    /// A sub-task, checked: walk takes any target, sit and lie an object, the others none.
    ///
    /// # Errors
    /// [`SubTaskError`] when the target does not fit the action.
    pub fn new(action: Action, target: Option<Target>) -> Result<Self, SubTaskError> {
        match (&action, &target) {
            (_, Some(Target::Point(x, y))) if !(x.is_finite() && y.is_finite()) => {
                return Err(SubTaskError::NonFinitePoint(*x, *y));
            }
            (Action::Walk | Action::Sit | Action::Lie, None) => {
                return Err(SubTaskError::MissingTarget(action));
            }
            (Action::Sit | Action::Lie, Some(t @ (Target::Point(..) | Target::User))) => {
                return Err(SubTaskError::NeedsObject(action, t.to_string()));
            }
            (Action::StandUp | Action::GetUp, Some(_)) => {
                return Err(SubTaskError::UnexpectedTarget(action));
            }
            _ => {}
        }
        Ok(Self { action, target })
    }

    /// Walk to a target.
    pub fn walk_to(target: Target) -> Self {
        Self {
            action: Action::Walk,
            target: Some(target),
        }
    }

    /// Walk to a named object.
    pub fn walk_to_object(name: impl Into<String>) -> Self {
        Self::walk_to(Target::object(name))
    }

    /// Walk to a floor point `(x, y)`, metres.
    pub fn walk_to_point(x: f32, y: f32) -> Self {
        Self::walk_to(Target::Point(x, y))
    }

    /// Walk to the user.
    pub fn walk_to_user() -> Self {
        Self::walk_to(Target::User)
    }

    /// Sit on a named object.
    pub fn sit_on(name: impl Into<String>) -> Self {
        Self {
            action: Action::Sit,
            target: Some(Target::object(name)),
        }
    }

    /// Lie on a named object.
    pub fn lie_on(name: impl Into<String>) -> Self {
        Self {
            action: Action::Lie,
            target: Some(Target::object(name)),
        }
    }

    /// Stand up (from sitting).
    pub fn stand_up() -> Self {
        Self {
            action: Action::StandUp,
            target: None,
        }
    }

    /// Get up (from lying).
    pub fn get_up() -> Self {
        Self {
            action: Action::GetUp,
            target: None,
        }
    }
}

impl fmt::Display for Target {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Target::Object(name) => f.write_str(name),
            // Shortest round-trip formatting: the text form parses back to the same floats.
            Target::Point(x, y) => write!(f, "{x:?} {y:?}"),
            Target::User => f.write_str("user"),
        }
    }
}

/// The text form of one sub-task (`walk to sofa`, `walk to 1.5 2.0`, `stand up`).
impl fmt::Display for SubTask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.action.phrase())?;
        match &self.target {
            Some(t) => write!(f, " {t}"),
            None => Ok(()),
        }
    }
}
