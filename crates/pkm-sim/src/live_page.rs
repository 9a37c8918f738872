//! The live page: what `pkm rt --live` (and the other live runs) serve at their address to a
//! browser. One self-contained HTML document like the replay (no network, nothing to
//! install): the robot drawn from its description (the scene of [`crate::replay`]), and a
//! Foxglove WebSocket client that connects back to the address it was loaded from and shows
//! the channels, the loop's state and the gains. Its script is bundled from `web/replay/`
//! (`src/live.js`) into `assets/live.min.js` (docs/live.md says how to rebuild it).

use pkm_model::RobotDescription;
use serde::Serialize;

use crate::replay::{html_page, PageParts, ReplayError};
use crate::scene::{scene_of, SceneGeometry};

/// The live page's script: three.js, the replay's robot drawing and the live client, bundled
/// and minified from `web/replay/`.
pub const LIVE_JS: &str = include_str!("../assets/live.min.js");

#[derive(Serialize)]
struct LiveHeader<'a> {
    format: &'static str,
    title: &'a str,
    scene: SceneGeometry,
}

/// The live page for a run of `robot` titled `title` (the scenario and the controller, say).
pub fn live_page_html(title: &str, robot: &RobotDescription) -> Result<String, ReplayError> {
    let header = LiveHeader {
        format: "pkm-live",
        title,
        scene: scene_of(robot)?,
    };
    let json = serde_json::to_string(&header).map_err(|e| ReplayError::Decode(e.to_string()))?;
    Ok(html_page(&PageParts {
        kind: "live",
        noun: "live page",
        title,
        header_json: &json,
        data_base64: None,
        script: LIVE_JS,
    }))
}
